"""Install the project (editable, with its dev extras) into the virtual environment running this.

``make`` calls it once per change of pyproject.toml. It installs with uv (a Rust resolver and
installer from PyPI: ~30 s for this project on 2 cores, against pip's ~220 s, most of which is
pip unpacking torch), itself installed into the environment with pip, and falls back to pip
when uv cannot be installed or fails. uv does not read pip's configuration, so the package
sources pip would use here (``pip config list``: index URL, extra index URLs, find-links
folders, a constraints file, a CA bundle) are handed to it as options; like pip, uv then takes
the best version from every index (``--index-strategy unsafe-best-match``). uv writes the
environment's bytecode as it installs (``--compile-bytecode``; pip does so by default, uv does
not): without it, wherever ``PYTHONDONTWRITEBYTECODE`` is set, every process compiles torch's and
transformers' sources again (here ``import g2p.train`` took 25.8 s, against 8.9 s compiled; a fresh
clone's ``make ablations`` 604 s against 543 s, the install's 35 s of compiling included).

    python scripts/install.py [--pip]      # --pip: skip uv
"""
from __future__ import annotations

import os
import shlex
import subprocess
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TARGET = [".[dev]"]
PIP = [sys.executable, "-m", "pip", "--disable-pip-version-check"]
# pip's configuration sources, later ones overriding earlier ones (pip's own order)
PRECEDENCE = ("global", "user", "site", ":env:")
UV_OPTIONS = {"index-url": "--index-url", "extra-index-url": "--extra-index-url", "find-links": "--find-links",
              "constraint": "--constraint"}


def pip_config() -> dict[str, list[str]]:
    """pip's effective configuration here (:func:`parse_pip_config` of ``pip config list``)."""
    return parse_pip_config(subprocess.run(PIP + ["config", "list"], capture_output=True, text=True, check=False).stdout)


def parse_pip_config(listing: str) -> dict[str, list[str]]:
    """The effective values of the options in a ``pip config list`` listing, by option name (a
    multi-valued option's values split on whitespace, as pip splits them)."""
    ranked: dict[str, tuple[int, list[str]]] = {}
    for line in listing.splitlines():
        key, sep, value = line.partition("=")
        scope, _, name = key.rpartition(".")
        if not sep or scope not in PRECEDENCE:
            continue
        rank = PRECEDENCE.index(scope)
        values = [v for quoted in shlex.split(value) for v in quoted.split()]  # pip quotes the whole value
        if name not in ranked or rank >= ranked[name][0]:
            ranked[name] = (rank, values)
    return {name: values for name, (_, values) in ranked.items()}


def uv_command(config: dict[str, list[str]]) -> tuple[list[str], dict[str, str]]:
    """``uv pip install`` with pip's package sources, and the environment it runs in."""
    cmd = [sys.executable, "-m", "uv", "pip", "install", "--quiet", "--python", sys.executable,
           "--index-strategy", "unsafe-best-match", "--compile-bytecode"]
    for name, flag in UV_OPTIONS.items():
        for value in config.get(name, []):
            cmd += [flag, value]
    env = dict(os.environ)
    if config.get("cert"):  # uv reads a CA bundle from SSL_CERT_FILE
        env.setdefault("SSL_CERT_FILE", config["cert"][0])
    return cmd + ["-e"] + TARGET, env


def main(argv: list[str]) -> int:
    t0 = time.time()
    if "--pip" not in argv:
        have_uv = subprocess.run(PIP + ["install", "-q", "uv"], cwd=ROOT, check=False).returncode == 0
        if have_uv:
            cmd, env = uv_command(pip_config())
            if subprocess.run(cmd, cwd=ROOT, env=env, check=False).returncode == 0:
                print(f"installed with uv in {time.time() - t0:.0f} s")
                return 0
        print("uv could not install the project; installing with pip", file=sys.stderr)
    code = subprocess.run(PIP + ["install", "-q", "-e"] + TARGET, cwd=ROOT, check=False).returncode
    if code == 0:
        print(f"installed with pip in {time.time() - t0:.0f} s")
    return code


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
