"""setup.sh installs through uv with pip's configured indexes mirrored (scripts/uv_args.sh)."""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]

PIP_CONFIG = """\
global.cert='/etc/ssl/certs/ca.crt'
global.constraint='/etc/pip/constraints.txt'
global.extra-index-url='file:///opt/a/simple file:///opt/b/simple'
global.find-links='/opt/wheels'
global.timeout='60'
:env:.find-links='/tmp/wheelhouse /opt/wheels'
:env:.default-timeout='180'
"""


def uv_args(tmp_path: Path, config: str) -> tuple[list[str], str]:
    """The uv options and SSL_CERT_FILE that uv_args makes from a ``pip config list`` output."""
    fake = tmp_path / "python"
    (tmp_path / "config.txt").write_text(config)
    fake.write_text(f"#!/bin/sh\ncat {tmp_path / 'config.txt'}\n")
    fake.chmod(0o755)
    script = (
        f"VPY={fake}; source {ROOT / 'scripts' / 'uv_args.sh'}; uv_args; "
        'printf "%s\\n" "${UVA[@]}"; echo "cert=${SSL_CERT_FILE:-}"'
    )
    env = {k: v for k, v in os.environ.items() if k != "SSL_CERT_FILE"}
    out = subprocess.run(
        ["bash", "-c", script], capture_output=True, text=True, check=True, env=env
    ).stdout.splitlines()
    return out[:-1], out[-1].removeprefix("cert=")


def test_pip_indexes_find_links_and_constraints_become_uv_options(tmp_path: Path) -> None:
    args, cert = uv_args(tmp_path, PIP_CONFIG)
    assert args == [
        "--python",
        str(tmp_path / "python"),
        "--index-strategy",
        "unsafe-best-match",
        "--constraint",
        "/etc/pip/constraints.txt",
        "--extra-index-url",
        "file:///opt/a/simple",
        "--extra-index-url",
        "file:///opt/b/simple",
        "--find-links",
        "/opt/wheels",
        # the PIP_FIND_LINKS entry adds the wheelhouse; the repeated /opt/wheels is dropped
        "--find-links",
        "/tmp/wheelhouse",
    ]
    assert cert == "/etc/ssl/certs/ca.crt"


def test_no_pip_config_means_uv_defaults(tmp_path: Path) -> None:
    args, cert = uv_args(tmp_path, "")
    assert args == ["--python", str(tmp_path / "python"), "--index-strategy", "unsafe-best-match"]
    assert cert == ""


def test_setup_sources_the_mirroring_and_installs_through_it() -> None:
    setup = (ROOT / "scripts" / "setup.sh").read_text()
    assert "source scripts/uv_args.sh" in setup
    assert 'step "torch 2.13.0 (CPU wheel)" install_q torch==2.13.0' in setup
    subprocess.run(["bash", "-n", str(ROOT / "scripts" / "setup.sh")], check=True)
