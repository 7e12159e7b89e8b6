"""Imported only by the ``forkserver`` of :mod:`index.executors` (in its preload list): loads
every compiled kernel of the core and runs one small fit, so that each worker or fit process
forked from it starts with the machine code, lazy imports and library probes in memory
instead of paying for them again (~0.5 s per process).

Importing this module does that work on purpose; nothing else imports it.
"""

from __future__ import annotations

import shapelib

from .worker import FileTask, prepare

shapelib.warmup()
prepare(FileTask(path=None, models=None, seed=0, options={}, n_samples=200, info={},
                 points=shapelib.generate("superquadric", size=(1.0, 0.7, 0.5),
                                          eps=(0.6, 1.2), n=200, seed=0)))
