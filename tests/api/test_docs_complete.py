"""Issue 15 item 1: every CLI command and every HTTP route is documented (docs/cli.md,
docs/http-api.md) and has help text."""

from __future__ import annotations

import re
from pathlib import Path

import click
from fastapi.routing import APIRoute

import api.cli  # noqa: F401  (registers every command)
from api.cli.common import cli
from api.routes import ROUTERS

REPO = Path(__file__).resolve().parents[2]


def _commands(group: click.Group, prefix: str = "") -> list[tuple[str, click.Command]]:
    out = []
    for name, cmd in sorted(group.commands.items()):
        out.append((prefix + name, cmd))
        if isinstance(cmd, click.Group):
            out += _commands(cmd, prefix + name + " ")
    return out


def test_every_cli_command_is_documented_and_has_help() -> None:
    text = (REPO / "docs" / "cli.md").read_text()
    headings = set(re.findall(r"^### shapelib (.+)$", text, re.M))
    names = {name for name, _ in _commands(cli)}
    assert names - headings == set(), "commands missing from docs/cli.md"
    assert headings - names == set(), "docs/cli.md documents commands that do not exist"
    for name, cmd in _commands(cli):
        assert (cmd.help or "").strip(), f"{name} has no help"


def test_every_http_route_is_documented() -> None:
    text = (REPO / "docs" / "http-api.md").read_text()
    documented = set(re.findall(r"^\| (GET|POST|PUT|PATCH|DELETE) \| `([^`]+)` \|", text, re.M))
    api_routes = [r for router in ROUTERS for r in router.routes if isinstance(r, APIRoute)]
    routes = {(m, r.path) for r in api_routes for m in r.methods if m != "HEAD"}
    assert len(routes) > 20
    assert routes - documented == set(), "routes missing from docs/http-api.md"
    assert documented - routes == set(), "docs/http-api.md lists routes that do not exist"
    for r in api_routes:
        assert r.summary or r.description, r.path
