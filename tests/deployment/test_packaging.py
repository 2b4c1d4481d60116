"""The installed package carries what it serves: the wheel, installed into a fresh virtual environment
outside the repository, applies its migrations and serves the dashboard (as the container image does)."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import httpx
import pytest

from carewatch.bench.net import free_port
from tests.support.api import wait_until_serving

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def installed(tmp_path_factory) -> Path:
    """A venv outside the repository with the CareWatch wheel; dependencies from the test venv (no network)."""
    tmp = tmp_path_factory.mktemp("wheel")
    source = tmp / "source"  # a copy: setuptools builds in the source tree, which must stay clean
    shutil.copytree(ROOT / "backend", source / "backend", ignore=shutil.ignore_patterns("__pycache__", "*.egg-info"))
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(ROOT / name, source / name)
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--quiet", "--no-deps", "--wheel-dir", str(tmp), str(source)],
        check=True,
        timeout=600,
    )
    (wheel,) = tmp.glob("carewatch-*.whl")
    venv = tmp / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True, timeout=120)
    py = venv / "bin" / "python"
    site = subprocess.run(
        [py, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
        check=True,
        capture_output=True,
        text=True,
    ).stdout.strip()
    # The test venv's packages as a plain path entry: its editable CareWatch (a .pth hook there) is not loaded.
    Path(site, "deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    subprocess.run(
        [py, "-m", "pip", "install", "--quiet", "--no-deps", "--no-index", str(wheel)], check=True, timeout=300
    )
    return venv


@pytest.mark.slow
def test_installed_wheel_migrates_and_serves_the_dashboard(installed, tmp_path):
    py = installed / "bin" / "python"
    where = subprocess.run(
        [py, "-c", "import carewatch; print(carewatch.__file__)"],
        cwd=tmp_path,
        check=True,
        capture_output=True,
        text=True,
    ).stdout
    assert str(ROOT) not in where and str(installed) in where  # the wheel's copy, not the checkout
    env = {k: v for k, v in os.environ.items() if not k.startswith(("CAREWATCH_", "DATABASE_URL"))}
    env |= {"CAREWATCH_DATA_DIR": str(tmp_path / "data"), "DATABASE_URL": f"sqlite:///{tmp_path / 'cw.db'}"}
    subprocess.run([installed / "bin" / "carewatch", "db", "upgrade"], cwd=tmp_path, env=env, check=True, timeout=120)
    port = free_port()
    proc = subprocess.Popen(
        [
            installed / "bin" / "carewatch",
            "serve",
            "--host",
            "127.0.0.1",
            "--port",
            str(port),
            "--log-level",
            "warning",
        ],
        cwd=tmp_path,
        env=env,
    )
    try:
        base = f"http://127.0.0.1:{port}"
        wait_until_serving(base, proc)
        page = httpx.get(f"{base}/")
        assert page.status_code == 200 and '<script type="module"' in page.text
        assert httpx.get(f"{base}/js/app.js").status_code == 200
        assert httpx.get(f"{base}/vendor/plotly.min.js").status_code == 200
    finally:
        proc.terminate()
        proc.wait(20)
