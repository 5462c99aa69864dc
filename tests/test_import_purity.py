"""covernet is pure math: importing it must not load the fleet's transports."""

from __future__ import annotations

import pkgutil
import subprocess
import sys

import pytest

import covernet

FORBIDDEN = ("zenoh", "pymavlink")
SUBMODULES = sorted(m.name for m in pkgutil.iter_modules(covernet.__path__, "covernet."))

PROBE = """
import importlib, json, sys
for name in sys.argv[1:]:
    importlib.import_module(name)
loaded = sorted(m for m in sys.modules if m.split(".")[0] in {forbidden!r})
print(json.dumps(loaded))
"""


def _loaded_after(*modules: str) -> list[str]:
    import json

    code = PROBE.format(forbidden=set(FORBIDDEN))
    out = subprocess.run(
        [sys.executable, "-c", code, *modules], capture_output=True, text=True, check=True, timeout=120
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_submodules_found() -> None:
    for name in ("covernet.simulate", "covernet.law", "covernet.planning", "covernet.network"):
        assert name in SUBMODULES


@pytest.mark.parametrize(
    "modules",
    [
        ("covernet",),
        ("covernet.simulate",),
        ("covernet.law",),
        ("covernet.planning",),
        tuple(SUBMODULES),
    ],
    ids=["covernet", "simulate", "law", "planning", "all-submodules"],
)
def test_import_loads_no_transport(modules: tuple[str, ...]) -> None:
    assert _loaded_after(*modules) == []


def test_probe_would_notice_a_transport() -> None:
    # the check is live: a module that does load one is reported
    import importlib.util

    for name in FORBIDDEN:
        if importlib.util.find_spec(name) is not None:
            assert name in _loaded_after(name)
            return
    pytest.skip("neither zenoh nor pymavlink is installed")
