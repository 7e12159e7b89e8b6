"""HTTP routes, one module per resource; :data:`ROUTERS` is what the app includes."""

from __future__ import annotations

from . import fits, generate, health, jobs, recover, search, specimens, ui

ROUTERS = [health.router, specimens.router, fits.router, search.router, jobs.router,
           recover.router, generate.router, ui.router]

__all__ = ["ROUTERS"]
