"""End to end in a real headless Chromium: generate a shape, upload a file, see the fitted
result, save it, find similar specimens, open the specimen page and rerun its fit.

The app runs under uvicorn on a free loopback port in a thread; Chromium is driven by
selenium through the system chromedriver (no driver download).  Screenshots are written to
``artifacts/`` at the repository root.  Skips when ``/usr/bin/chromium`` is missing.
"""

from __future__ import annotations

import shutil
import socket
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

CHROMIUM = Path("/usr/bin/chromium")
DRIVER = Path(shutil.which("chromedriver") or "/usr/bin/chromedriver")
ARTIFACTS = Path(__file__).resolve().parents[2] / "artifacts"

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(not CHROMIUM.exists(), reason="/usr/bin/chromium is missing "
                       "(apt-get install -y chromium chromium-driver)"),
    pytest.mark.skipif(not DRIVER.exists(), reason="chromedriver is missing "
                       "(apt-get install -y chromium-driver)"),
]
webdriver = pytest.importorskip("selenium.webdriver", reason="selenium is not installed")
uvicorn = pytest.importorskip("uvicorn", reason="uvicorn is not installed")

from selenium.webdriver.common.by import By  # noqa: E402
from selenium.webdriver.support import expected_conditions as EC  # noqa: E402
from selenium.webdriver.support.ui import WebDriverWait  # noqa: E402

FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--disable-dev-shm-usage", "--window-size=1400,1000"]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.fixture
def server(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Iterator[str]:
    from api.app import create_app
    from api.settings import ApiSettings

    for var in ("SHAPELIB_API_KEY", "SHAPELIB_API_KEY_READS", "SHAPELIB_DB"):
        monkeypatch.delenv(var, raising=False)
    app = create_app(ApiSettings(db=str(tmp_path / "e2e.db")))
    port = _free_port()
    srv = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning",
                                        lifespan="on"))
    th = threading.Thread(target=srv.run, daemon=True)
    th.start()
    deadline = time.monotonic() + 30
    while not srv.started:
        if time.monotonic() > deadline or not th.is_alive():
            pytest.fail("the server did not start")
        time.sleep(0.05)
    yield f"http://127.0.0.1:{port}"
    srv.should_exit = True
    th.join(30)


@pytest.fixture
def browser(tmp_path: Path) -> Iterator[object]:
    from selenium.webdriver.chrome.options import Options
    from selenium.webdriver.chrome.service import Service

    opts = Options()
    opts.binary_location = str(CHROMIUM)
    for f in FLAGS:
        opts.add_argument(f)
    opts.add_argument(f"--user-data-dir={tmp_path / 'chromium-profile'}")
    drv = webdriver.Chrome(service=Service(executable_path=str(DRIVER)), options=opts)
    drv.set_page_load_timeout(60)
    yield drv
    drv.quit()


def _seed_library(base: str) -> None:
    import httpx
    import numpy as np

    import shapelib

    shapes = {"sphere": ((1, 1, 1), (1, 1)), "cube": ((1, 1, 1), (0.2, 0.2)),
              "cigar": ((0.4, 0.4, 2.0), (1, 1))}
    with httpx.Client(base_url=base, timeout=60) as c:
        for i, (name, (size, eps)) in enumerate(shapes.items()):
            pts = shapelib.generate("superquadric", size=size, eps=eps, n=1500, seed=i)
            text = "\n".join(" ".join(f"{v:.8g}" for v in p) for p in np.asarray(pts))
            r = c.post("/specimens", files={"file": (f"{name}.xyz", text.encode())},
                       data={"label": "seed"})
            assert r.status_code == 201, r.text


def _shot(drv, name: str) -> Path:
    ARTIFACTS.mkdir(exist_ok=True)
    p = ARTIFACTS / name
    drv.save_screenshot(str(p))
    return p


def test_generate_upload_fit_save_search(server: str, browser, tmp_path: Path) -> None:
    import numpy as np

    import shapelib

    drv = browser
    wait = WebDriverWait(drv, 90)
    _seed_library(server)
    errors: list[str] = []

    # 1. generation: the 3D view is drawn and follows a slider
    drv.get(server + "/ui#generate")
    wait.until(lambda d: d.find_element(By.ID, "gen-plot").get_attribute("data-ready") == "1")
    assert drv.execute_script("return typeof Plotly") == "object"
    drv.execute_script("const e = document.getElementById('gen-e1'); e.value = 0.3;"
                       "e.dispatchEvent(new Event('input'));")
    wait.until(EC.text_to_be_present_in_element((By.ID, "gen-e1-out"), "0.3"))
    wait.until(lambda d: d.execute_script(
        "const g = document.getElementById('gen-plot'); return g.data && g.data.length"))
    n_mesh = drv.execute_script("return document.getElementById('gen-plot').data[0].x.length")
    assert n_mesh > 100
    _shot(drv, "e2e-generate.png")

    # 2. recovery: upload a point file, fit it, see the result over the data
    pts = shapelib.generate("superquadric", size=(0.45, 0.4, 1.9), eps=(1, 1), n=2000, seed=9)
    scan = tmp_path / "upload-cigar.xyz"
    np.savetxt(scan, pts)
    drv.get(server + "/ui#recover")
    drv.find_element(By.ID, "rec-file").send_keys(str(scan))
    wait.until(EC.text_to_be_present_in_element((By.ID, "rec-source"), "upload-cigar.xyz"))
    drv.find_element(By.ID, "rec-fit").click()
    wait.until(EC.text_to_be_present_in_element((By.ID, "rec-result"), "Fitted"))
    assert "done" in drv.find_element(By.ID, "rec-status").text
    traces = drv.execute_script(
        "return document.getElementById('rec-plot').data.map(t => t.type)")
    assert traces == ["scatter3d", "mesh3d"]
    # save it to the library
    name = drv.find_element(By.ID, "rec-name")
    name.clear()
    name.send_keys("browser-cigar")
    drv.find_element(By.ID, "rec-save").click()
    link = wait.until(EC.presence_of_element_located((By.ID, "rec-saved-link")))
    assert "browser-cigar" in link.text
    _shot(drv, "e2e-recover.png")

    # 3. search: similar specimens with distances and small renderings
    drv.find_element(By.ID, "rec-similar").click()
    wait.until(lambda d: len(d.find_elements(By.CSS_SELECTOR, "#search-results .result-row")) >= 3)
    rows = drv.find_elements(By.CSS_SELECTOR, "#search-results .result-row")
    names = [r.find_elements(By.TAG_NAME, "td")[2].text for r in rows]
    assert names[0] == "browser-cigar" and "cigar" in names[:2], names
    dist = [float(r.find_element(By.CLASS_NAME, "dist").text) for r in rows]
    assert dist == sorted(dist)
    wait.until(lambda d: d.execute_script(
        "return [...document.querySelectorAll('#search-results img.thumb')]"
        ".every(i => i.complete && i.naturalWidth > 0)"))
    _shot(drv, "e2e-search.png")

    # 4. specimen page: parameters, provenance, rerun
    rows[0].find_element(By.TAG_NAME, "a").click()
    wait.until(EC.text_to_be_present_in_element((By.ID, "sp-title"), "browser-cigar"))
    wait.until(EC.text_to_be_present_in_element((By.ID, "sp-params"), "size"))
    drv.find_element(By.ID, "sp-rerun").click()
    match = wait.until(EC.presence_of_element_located((By.ID, "sp-match")))
    assert match.text == "match"
    wait.until(lambda d: d.execute_script(
        "const i = document.getElementById('sp-png'); return i.complete && i.naturalWidth > 0"))
    _shot(drv, "e2e-specimen.png")

    for entry in drv.get_log("browser") if hasattr(drv, "get_log") else []:
        if entry.get("level") == "SEVERE" and "favicon" not in entry.get("message", ""):
            errors.append(entry["message"])
    assert not errors, errors
    assert drv.find_element(By.ID, "toast").get_attribute("hidden") is not None
