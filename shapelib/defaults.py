"""Every numeric default and tolerance of the core, in one documented place.

Change a value here and every fitter, sampler and test uses it.  Values that the benchmark or a
test measured carry the reason in a comment.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Tolerances:
    """Numeric defaults of :mod:`shapelib`.

    Attributes
    ----------
    eps_min, eps_max : float
        Bounds of every superquadric exponent (3D ``eps1``, ``eps2``; 2D ``eps``).  Exponents
        below 0.1 make the inside-outside function numerically stiff (powers of 20 and more);
        above 1.9 the shape becomes a star/pinched and ``grad F`` is unbounded on the axes.
        2D uses the same range: star shapes (eps > 2) are not allowed in the plain model.
    size_min_rel, size_max_rel : float
        Smallest and largest semi-axis, relative to the cloud's RMS radius about its centroid.
        The upper bound stops partial views from running off to infinitely long cylinders
        (which explain half a surface almost as well as the true closed shape).
    tiny : float
        Floor used before taking logs of |coordinates| so that points on a symmetry plane have
        finite derivatives.
    min_points_factor : int
        A fit needs at least ``min_points_factor * n_params`` points.
    degenerate_rel : float
        A cloud whose smallest principal spread is below this fraction of its largest is flat
        (coplanar in 3D, collinear in 2D).
    lm_ftol, lm_xtol, lm_gtol : float
        Convergence tolerances passed to :func:`scipy.optimize.least_squares`.
    lm_max_nfev : int
        Evaluation budget of the final Levenberg-Marquardt polish.
    stall_steps, stall_stretches, stall_rtol : float
        A polish that used its ``lm_max_nfev`` steps goes on in stretches of ``stall_steps``
        (at most ``stall_stretches``) while each lowers the EOF by at least ``stall_rtol``
        (relative); a stretch that gains less ends it as converged (stalled): on a real shape
        an LM that still moves after 200 steps crawls along a flat valley, where the fit's
        shape no longer changes.
    start_points : int
        Points used by multi-start probes (a seeded subsample), so probes stay cheap.
    finalists, final_points : int
        Probe survivors that each converge on a ``final_points`` subsample; the best there
        goes on to the polish.
    polish_points : int
        Points of the subsample stage of the LM polish (the last stage uses all points).
    escalate_factor, escalate_floor : float
        A fit whose RMS radial residual exceeds ``escalate_factor * local noise +
        escalate_floor`` (normalised units) is taken to sit in a wrong basin, and a wider set
        of starts (partial-view centres included) is searched.  1.5: correct fits measured
        1.1-1.4x the local noise (radial distance overstates the normal one on pinched
        shapes), wrong basins 1.6x and more.
    escalate_eps : tuple of float
        Exponent levels of the escalation's starts.
    start_eps : tuple of float
        Exponent levels of the moment starts of the first probe.
    polish_rtol : float
        The compiled final polish stops when an accepted step lowers the EOF by less than this
        fraction.  On a superquadric's samples Gauss-Newton converges quadratically and any
        tight value costs a step or two; on a real shape (large residuals) it converges
        linearly, and 1e-10 cost 15% more time than 1e-8 for no change in the fitted model
        (80 PSB models: same success and stability; bench_fit: same recovery and errors).
    em_steps : int
        Marquardt steps per M-step of the EM loop (a generalised EM: partial M-steps).
    em_tol : float
        EM stops when no inlier probability moved by more than this.
    em_sigma_factor : float
        EM's Gaussian spread (radial distance) is at most this multiple of the local surface
        noise (:func:`~shapelib.fit_noise.local_noise`): radial distance overstates the normal
        one by up to 1.4x on pinched shapes (see ``escalate_factor``).  Measured: 1.5, 2, 3
        and 5 all recover the 20 benchmark clouds with 20% strays (unbounded: 19), 2 also 60
        others (unbounded: 59) and 14 of 30 with 40% strays (unbounded: none).
    em_prior_range : (float, float)
        EM's prior inlier fraction stays in this range: a mixture with no strays, or no
        surface, has no gradient to leave it by.
    rerank_gain : float
        After EM, the starts re-ranked on its inliers replace its fit only when the best
        probe is below this fraction of its EOF (a clear gain, not a probe's noise).
    consensus_noise : float
        The robust escalation counts points within this many noise levels of a candidate's
        surface (a 3-sigma band of the measured noise).
    density_points : int
        Seeded subsample on which stray points are detected (k-NN density) and the EM
        iterations run.
    sparse_fraction : float
        ``robust="auto"`` turns the robust stage on when more than this fraction of the density
        subsample lies in sparse neighbourhoods.
    robust_iters : int
        Maximum outer EM iterations of the robust (Gaussian + uniform mixture) fit.
    robust_collapse : float
        Smallest inlier fraction a robust stage may end with before the unweighted fit is
        reported instead (the benchmark's 20% strays leave ~80%; a stage that keeps less has
        explained a part of the shape, not removed strays).
    robust_min_weight : float
        Points whose inlier probability is below this are reported as outliers.
    centre_margin : float
        The fitted centre stays inside the data's bounding box grown by this fraction of its
        span on each side.
    turn_ratio : float
        Two principal variances closer than this ratio leave the axes in their plane
        ill-determined, so multi-start adds a start turned by pi/4 in that plane.
    percentile : float
        Percentile of |projection| used for the moment size estimate (robust to strays).
    tie_z : float
        Two fits of the same points tie unless the mean per-point excess of squared EOF
        residuals of the worse one is more than ``tie_z`` standard errors above zero; ties go
        to the minimum volume (:func:`~shapelib.fit_select.choose`).  A wrong basin of a
        superquadric's samples is hundreds of standard errors worse; basins of a real shape
        that a resampling reorders are within a few.  10 made PSB fits a little more stable
        but chose the smaller, wrong basin on 4 of the 20 half views of bench_fit.
    choose_criterion : {"eof", "ties", "surface"}
        How a 3D fit chooses among its candidates (2D fits always use ``"eof"``): ``"eof"``
        (the default) as described under ``tie_z``, the incumbent or the minimum volume
        settling ties; ``"ties"``: the same test, its ties settled by the lowest two-sided
        surface distance (:mod:`shapelib.fit_criterion`); ``"surface"``: the lowest
        distance alone.  With either of the latter an ``"auto"`` robust fit also faces the
        unweighted one (:func:`~shapelib.fit_select.robust_or_plain`).  Measured by
        ``tests/bench/analyze_stability_search.py`` (two subsets of 150 PSB models,
        two-halves top-1 %, one run): ``"eof"`` 0.640 / 0.727, ``"ties"`` 0.710 / 0.763
        (0.727 / 0.820 with ``tie_z=10``), ``"surface"`` 0.690 / 0.830, at 11-20 ms more
        CPU per 1,024-point half than ``"eof"``'s 32 ms; on bench_fit's cases
        (``analyze_choose_synthetic.py``) ``"surface"`` loses the half views (the true
        surface hangs half in empty space), ``"ties"`` with ``tie_z=10`` sits at their
        floors, and the robust/unweighted comparison triples the 20 %-outlier case's CPU.
        So the default stays ``"eof"``.
    probe_rounds, escalate_rounds : tuple of (int, int)
        Successive-halving schedules of the probe, ``(keep, Marquardt steps)`` per round: the
        first ranking of the moment starts, and the escalation's wider start set.  Every
        wide start gets 10 steps before the first cut: racing them for 4 steps and keeping the
        best 12 (CPU median on 150 PSB models 39.3 -> 34.5 ms) abandoned the right basin on
        bench_fit's half-cut views (recovered 1.0 -> 0.9), on a synthetic two-part union
        (``decompose`` found 5 parts for 2) and on the footbones scan (``segment_fit`` made
        no split), and in the robust stage on 1 of 20 clouds with 20% outliers.
    partial_offset : float
        A 3D fit whose centre lies farther from the (inlier) centroid than this fraction of a
        semi-axis, along that axis, is taken to be of a partial view and gets a final polish
        in the orthogonal distance (:mod:`shapelib.orthogonal`) when the model also explains it
        down to its noise (a real whole shape's centroid is off its fit's centre too, and
        there the orthogonal finish made fits less stable).  Area-weighted samples of a
        whole surface have their centroid at the centre (measured on the benchmark's full
        clouds, clean, noisy or with strays: at most 0.04); half-cut views measured 0.26-0.58.
    rim_neighbours, rim_gap : int, float
        Rim points (:mod:`shapelib.rim`): a point whose ``rim_neighbours`` nearest neighbours,
        projected onto its tangent plane, leave an empty sector wider than ``rim_gap``
        (radians, 135 degrees) lies on the boundary of the sampled surface.  Measured on
        whole benchmark shapes at 1% noise: 16 neighbours and 108 degrees flag 8% of the
        points (random sampling gaps), 32 and 135 degrees none in 20,000.
    rim_min_points : int
        A sample with fewer rim points has no rim (is taken to be of a closed surface).
    rim_points : int
        The rim test runs on at most this many points (seeded subsample): its k-NN query is
        most of its cost (7 ms for 1,000 points, 15 ms for 2,000).
    rim_se_floor : float
        Floor of the rim centroid's standard error along the rim normal (normalised units,
        unit RMS radius), so that the rim prior is never surer than the rim estimate's own
        bias: on the benchmark's half views (1,000-point subsamples, 1% noise) the corrected
        centroid lies within 1.2% of the largest semi-axis of the centre in 9 of 10 views.
    """

    eps_min: float = 0.1
    eps_max: float = 1.9
    size_min_rel: float = 1e-3
    size_max_rel: float = 4.0
    tiny: float = 1e-12
    min_points_factor: int = 2
    degenerate_rel: float = 1e-3
    lm_ftol: float = 1e-8
    lm_xtol: float = 1e-8
    lm_gtol: float = 1e-10
    lm_max_nfev: int = 200
    stall_steps: int = 50
    stall_stretches: int = 4
    stall_rtol: float = 1e-5
    start_points: int = 160
    polish_points: int = 800
    finalists: int = 2
    final_points: int = 400
    escalate_factor: float = 1.5
    escalate_floor: float = 2e-3
    escalate_eps: tuple[float, ...] = (0.4, 1.0, 1.6)
    start_eps: tuple[float, ...] = (1.0,)
    polish_rtol: float = 1e-8
    robust_iters: int = 12
    em_steps: int = 5
    em_tol: float = 0.05
    em_sigma_factor: float = 2.0
    em_prior_range: tuple[float, float] = (0.05, 0.999)
    rerank_gain: float = 0.9
    consensus_noise: float = 3.0
    density_points: int = 500
    sparse_fraction: float = 0.03
    robust_min_weight: float = 0.5
    robust_collapse: float = 0.2
    percentile: float = 97.5
    turn_ratio: float = 1.5
    centre_margin: float = 0.1
    partial_offset: float = 0.15
    rim_neighbours: int = 32
    rim_gap: float = 0.75 * 3.141592653589793
    rim_min_points: int = 12
    rim_points: int = 1000
    rim_se_floor: float = 5e-3
    tie_z: float = 3.0
    choose_criterion: str = "eof"
    probe_rounds: tuple[tuple[int, int], ...] = ((99, 4), (4, 6))
    escalate_rounds: tuple[tuple[int, int], ...] = ((99, 10), (6, 15), (3, 15))

    def __post_init__(self) -> None:
        if self.choose_criterion not in ("eof", "ties", "surface"):
            raise ValueError(f"choose_criterion must be 'eof', 'ties' or 'surface', got "
                             f"{self.choose_criterion!r}")


TOL = Tolerances()


@dataclass(frozen=True)
class CanonicalTolerances:
    """Tolerances of the canonical form and of the minimum-volume choice
    (:mod:`shapelib.canonical`).

    Equalities are judged at ``max(floor, factor * noise)``, with ``noise`` the data's residual
    level as a fraction of the largest semi-axis (``FitResult.canonical`` passes
    ``rms_radial / max(size)``); a bare parameter set has no noise and gets the floors.  Two
    surfaces that differ by less than the data's noise are one surface to the data.

    Attributes
    ----------
    size_equal : float
        Floor: two semi-axes are equal when they differ by at most this fraction of the larger.
    eps_equal : float
        Floor: two exponents (or an exponent and 1) are equal when they differ by at most this.
    noise_size : float
        Sizes are equal within ``noise_size * noise`` (relative): a size change of ``d`` moves
        the surface by at most ``d`` of the size.
    noise_eps : float
        Exponents are equal within ``noise_eps * noise``: an exponent change ``d`` moves the
        surface by at most ``log(2)/2 * d`` (relative, on the diagonals), so
        ``1 / (log(2)/2) = 2.885``.
    noise_pi4 : float
        The diamond-ish member (section exponent above 1) of the pi/4 pair is replaced by the
        square-ish one when the pair's RMS radial gap is at most ``noise_pi4 * noise``.
    eof_rel : float
        Candidate fits whose EOF is within this fraction of the best are "equally good" for
        :func:`~shapelib.canonical.select_min_volume` (2 %: the spread of EOF between the pi/4
        pair at 1 % noise).
    volume_rel : float
        Floor: volumes within this fraction of the smallest are equal for
        ``select_min_volume`` (the pi/4 pair's areas agree to 1e-4 in theory and to 5e-4 in
        fits at 1 % noise, so a smaller difference cannot tell the pair apart).
    noise_volume : float
        Volumes are equal within ``noise_volume * dim * noise``: moving the surface by the
        noise changes the volume by ``dim * noise`` (relative).
    """

    size_equal: float = 1e-6
    eps_equal: float = 1e-6
    noise_size: float = 1.0
    noise_eps: float = 2.885
    noise_pi4: float = 1.0
    eof_rel: float = 0.02
    volume_rel: float = 2e-3
    noise_volume: float = 1.0


CANON = CanonicalTolerances()


@dataclass(frozen=True)
class ExtendedDefaults:
    """Defaults of the progressive extended fit (one documented place).

    Attributes
    ----------
    control_points : (int, int)
        Minimum and maximum control values per exponent function.
    rel_tol : float
        A level "improves" when the EOF drops by at least this fraction.  Measured: on 4,000
        points with 0.5% noise the EOF gain of a level that adds no shape is below 0.3%.
    patience : int
        Consecutive non-improving levels before stopping.  Levels are not nested (p and p + 1
        equally spaced knots), so one level can miss and the next one recover.
    level_max_nfev : int
        LM evaluation budget of each level.
    ga_population, ga_generations : int
        GA settings of each level (optimizer "ga" / "hybrid").
    ga_points : int
        Subsample used by the GA objective.
    size_max : float
        Largest semi-axis in the normalised frame (unit RMS radius).  Exponents stay below 2,
        so the surface passes through ``(+-a1, 0, 0)`` etc. and a good fit has every semi-axis
        within the cloud's reach; without the bound a poorly fitting cloud (several parts) can
        drift to slabs hundreds of times its size.
    frame_levels : int
        3D: levels that every starting frame (:func:`_frames`) runs before only the best one
        goes on.  The wrong frame shows by then; measured on the 3D benchmark shapes: the same
        errors as running every frame to the end at about 0.65x the time.  2D frames differ
        in the knots' phase, which matters at every level (pruning after two levels raised
        the mean Momocs contour error at p = 10 from 0.051 to 0.052 and at p = 6 from 0.060
        to 0.065), and 2D levels are cheap, so both run to the end.
    turn_ratio : float
        3D: equatorial semi-axes closer than this ratio leave the frame's orientation about
        its latitude axis ill-determined; :func:`_frames` then adds starts turned by +-pi/4.
        The plain fit's own ratio is uncertain by several percent: the two plain basins of
        one near-spherical benchmark shape (true ratio 1.04) put it at 1.078 and 1.101.
    level_points : int
        Points (a seeded subsample) each level is fitted on; the chosen level is then polished
        on every point.  Measured on 4,000-point clouds: the same final error as fitting every
        level on all points, at about a third of the time.
    lm_rtol : float
        The compiled level polish stops when an accepted step lowers the EOF by less than this
        fraction (the ``ftol`` of the scipy path it replaces).
    level_rtol_2d : float
        2D: ``lm_rtol`` of the levels ``p >= 2`` (level 1 keeps ``lm_rtol``).  Measured on the
        quick benchmark's 21 Momocs outlines to p = 10: a quarter fewer evaluations, the mean
        contour errors at p = 1, 6, 10 no higher (p = 2 higher by 2e-5 of 0.0985), while
        1e-5 raised p = 10 from 0.0510 to 0.0512, and polishing the chosen level on to
        ``lm_rtol`` raised p = 6 and 10 by 1e-4 and 2e-5 (a lower weighted EOF, not a lower
        contour error).  3D levels keep ``lm_rtol`` (not measured).
    """

    control_points: tuple[int, int] = (1, 10)
    rel_tol: float = 0.01
    patience: int = 2
    level_max_nfev: int = 60
    ga_population: int = 32
    ga_generations: int = 40
    ga_points: int = 600
    level_points: int = 1000
    turn_ratio: float = 1.15
    frame_levels: int = 2
    size_max: float = 4.0
    lm_rtol: float = 1e-8
    level_rtol_2d: float = 1e-6


EXT = ExtendedDefaults()


@dataclass(frozen=True)
class DecomposeDefaults:
    """Defaults of :func:`shapelib.decompose` (multi-part decomposition).

    Attributes
    ----------
    max_parts_limit : int
        Largest ``max_parts`` accepted: every split costs a few part fits, and beyond this many
        parts a part of a 2,048-point cloud holds too few points to fix 11 parameters.
    min_share : float
        Default fewest points of a part, as a fraction of the cloud (see ``min_points``); a
        smaller group is a few strays, not a part.
    min_points_floor : int
        Default fewest points of a part in absolute terms (at least this many even for small
        clouds; a plain 3D part has 11 parameters).
    reassign_rounds : int
        Rounds of the final "every point to its nearest part surface, refit the parts that
        changed" over every part.  One: on 40 PSB train models (``diag_decompose.py --n 40``)
        three rounds gave the same median surface distance (0.0173) with 17% more part
        fits (median 59.5 against 51).
    penalty : float
        Factor on the BIC's parameter term ``k log N``: 1 is the plain Bayesian information
        criterion.
    noise_floor : float
        Smallest residual RMS the criterion resolves, as a fraction of the cloud's RMS radius:
        below it (noise-free synthetic data) splitting an already exact part would still look
        like a gain, from rounding.
    stray_sigmas : float
        The criterion truncates residuals at this many robust standard deviations (1.4826
        times the median absolute residual): farther points are strays, costing the same
        wherever they lie (3: the usual Gaussian outlier cut).
    spacing_neighbours, link_spacings : int, float
        The cloud's point spacing is the median distance to the ``spacing_neighbours``-th
        nearest neighbour; badly explained points closer than ``link_spacings`` spacings are
        one group (a limb) for the "strays" split candidate.
    stray_neighbours : int
        ``k`` of the k-NN sparse-point test that flags strays before the search.
    surface_samples, surface_resolution : int
        Samples of each part's surface (from a mesh of that resolution) for the criterion's
        surface-to-cloud term.
    split_fallback_iters : int
        Lloyd iterations of the 2-means split used when a part has no concavity to split at.
    """

    max_parts_limit: int = 32
    min_share: float = 0.02
    min_points_floor: int = 30
    reassign_rounds: int = 1
    penalty: float = 1.0
    noise_floor: float = 1e-3
    stray_sigmas: float = 3.0
    spacing_neighbours: int = 4
    link_spacings: float = 2.0
    stray_neighbours: int = 8
    surface_samples: int = 256
    surface_resolution: int = 32
    split_fallback_iters: int = 10


DEC = DecomposeDefaults()
