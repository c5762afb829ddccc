"""Runs SUMO's command-line tools (netgenerate, netconvert, randomTrips) reproducibly.

This is the only module that knows where the SUMO binaries live. The eclipse-sumo wheel
ships them; a missing install fails here, with the fix in the message.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from functools import cache
from pathlib import Path

INSTALL_HINT = (
    "SUMO is installed with the project: run `make setup`, or "
    "`pip install eclipse-sumo==1.28.0` in the active environment."
)

# SUMO stamps every output with a comment holding the date and the command line; dropping
# it is what makes the same recipe and seed give byte-identical files.
_GENERATED_HEADER = re.compile(r"<!-- generated on .*?-->\s*", re.S)


class SumoError(RuntimeError):
    """A SUMO tool is missing or failed."""


@cache
def sumo_home() -> Path:
    """The SUMO install folder (it holds bin/, tools/ and data/)."""
    env_home = os.environ.get("SUMO_HOME")
    try:
        import sumo  # noqa: PLC0415 - the wheel's package sets SUMO_HOME on import
    except ImportError as err:
        if env_home and (Path(env_home) / "bin").is_dir():
            return Path(env_home)
        raise SumoError(f"SUMO is not installed (cannot import `sumo`). {INSTALL_HINT}") from err
    return Path(sumo.SUMO_HOME)


def binary(name: str) -> Path:
    """Path of a SUMO executable such as "netgenerate"; raises SumoError if it is absent."""
    path = sumo_home() / "bin" / name
    if not path.is_file() or not os.access(path, os.X_OK):
        raise SumoError(f"SUMO binary {name!r} not found at {path}. {INSTALL_HINT}")
    return path


def tool(name: str) -> Path:
    """Path of a SUMO python tool such as "randomTrips.py"."""
    path = sumo_home() / "tools" / name
    if not path.is_file():
        raise SumoError(f"SUMO tool {name!r} not found at {path}. {INSTALL_HINT}")
    return path


def _run(cmd: list[str], cwd: Path, what: str) -> None:
    env = dict(os.environ, SUMO_HOME=str(sumo_home()))
    # SUMO's tools look for their siblings (duarouter) on PATH first.
    env["PATH"] = f"{sumo_home() / 'bin'}{os.pathsep}{env.get('PATH', '')}"
    proc = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        detail = (proc.stderr or proc.stdout).strip().splitlines()
        tail = "\n  ".join(detail[-6:]) if detail else "(no output)"
        raise SumoError(f"{what} failed (exit {proc.returncode}):\n  {tail}")


def strip_header(path: Path) -> None:
    """Remove SUMO's "generated on <date>" comments so that outputs are reproducible."""
    text = path.read_text(encoding="utf-8")
    cleaned = _GENERATED_HEADER.sub("", text)
    if cleaned != text:
        path.write_text(cleaned, encoding="utf-8")


def netgenerate(args: list[str], output: Path) -> None:
    """Run netgenerate with `args`, writing the network to `output`."""
    _run([str(binary("netgenerate")), *args, "--output-file", output.name], output.parent, "netgenerate")
    strip_header(output)


def netconvert(args: list[str], output: Path) -> None:
    """Run netconvert with `args`, writing the network to `output`."""
    _run([str(binary("netconvert")), *args, "--output-file", output.name], output.parent, "netconvert")
    strip_header(output)


def random_trips(args: list[str], net: Path, routes: Path) -> None:
    """Run randomTrips.py (and duarouter through it) on `net`, writing routed `routes`.

    The intermediate trip file is written beside `routes` and removed afterwards.
    """
    binary("duarouter")  # randomTrips calls it; fail early with the install hint
    trips = routes.with_name(routes.name.replace(".rou.xml", ".trips.xml"))
    cmd = [
        sys.executable,
        str(tool("randomTrips.py")),
        "--net-file",
        net.name,
        "--output-trip-file",
        trips.name,
        "--route-file",
        routes.name,
        *args,
    ]
    try:
        _run(cmd, routes.parent, f"randomTrips for {routes.name}")
    finally:
        trips.unlink(missing_ok=True)
        routes.with_name(routes.name.replace(".rou.xml", ".rou.alt.xml")).unlink(missing_ok=True)
    strip_header(routes)
