"""One JupyterLab and one headless Chromium for the browser tests (marker ``browser``).

* ``lab``: JupyterLab serving a temporary copy of ``notebooks/`` (with ``data/`` next to
  it, as ``../data`` in the notebooks expects), on a free port with a random token, its
  config, runtime and settings folders inside the temporary folder. Shut down at the end.
* ``page``: Debian's ``/usr/bin/chromium`` driven by Playwright (the wheel's own driver;
  no browser is downloaded), 1366 x 768, a new empty profile.
* :class:`Kernel`: asks a notebook's kernel for values directly (jupyter_client on the
  kernel's connection file), so the browser's outputs are left alone.

Screenshots of failures go to ``$LABKIT_BROWSER_SHOTS`` (default: a new temporary folder);
the folder is printed at the start of the run and each screenshot's path with its failure.
"""

from __future__ import annotations

import json
import os
import secrets
import shutil
import socket
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
CHROMIUM = Path("/usr/bin/chromium")
CHROMIUM_ARGS = ["--no-sandbox", "--headless", "--disable-gpu", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync", "--no-first-run", "--disable-quic"]
VIEWPORT = {"width": 1366, "height": 768}
#: JupyterLab settings of the test profile: every cell in the DOM (no windowing), no news, no update checks.
LAB_SETTINGS = {
    "@jupyterlab/notebook-extension/tracker.jupyterlab-settings": {"windowingMode": "none"},
    "@jupyterlab/apputils-extension/notification.jupyterlab-settings": {"fetchNews": "false",
                                                                         "checkForUpdates": False},
}


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Lab:
    """A running JupyterLab: ``url(path)``, ``api(path)`` and the folders it uses."""

    def __init__(self, home: Path) -> None:
        self.home = home
        self.notebooks = home / "course" / "notebooks"
        self.runtime = home / "runtime"
        self.port = _free_port()
        self.token = secrets.token_hex(16)
        self.proc: subprocess.Popen | None = None
        self.log = home / "jupyterlab.log"

    def url(self, path: str = "lab") -> str:
        return f"http://127.0.0.1:{self.port}/{path}?token={self.token}"

    def api(self, path: str):
        with urllib.request.urlopen(self.url(f"api/{path}"), timeout=5) as r:
            return json.loads(r.read())

    def delete(self, path: str) -> None:
        req = urllib.request.Request(self.url(f"api/{path}"), method="DELETE")
        urllib.request.urlopen(req, timeout=10).close()

    def start(self, timeout: float = 60.0) -> None:
        shutil.copytree(ROOT / "notebooks", self.notebooks,
                        ignore=shutil.ignore_patterns("runs", ".ipynb_checkpoints"))
        shutil.copytree(ROOT / "data", self.home / "course" / "data")
        settings = self.home / "settings"
        for name, value in LAB_SETTINGS.items():
            f = settings / name
            f.parent.mkdir(parents=True, exist_ok=True)
            f.write_text(json.dumps(value))
        env = dict(os.environ, JUPYTER_CONFIG_DIR=str(self.home / "config"),
                   JUPYTER_RUNTIME_DIR=str(self.runtime), JUPYTER_DATA_DIR=str(self.home / "data"),
                   IPYTHONDIR=str(self.home / "ipython"), MPLBACKEND="module://matplotlib_inline.backend_inline",
                   JUPYTER_PLATFORM_DIRS="1")
        # the kernels must find this venv's python (the data dir is empty: no user kernelspecs)
        env["PATH"] = str(Path(sys.executable).parent) + os.pathsep + env.get("PATH", "")
        cmd = [sys.executable, "-m", "jupyter", "lab", "--no-browser", f"--port={self.port}",
               "--ServerApp.ip=127.0.0.1", f"--ServerApp.token={self.token}", f"--notebook-dir={self.notebooks}",
               f"--LabApp.user_settings_dir={settings}", f"--LabApp.workspaces_dir={self.home / 'workspaces'}",
               "--LabApp.news_url=None", "--LabApp.check_for_updates_class=jupyterlab.NeverCheckForUpdate",
               "--ServerApp.port_retries=0",
               # window.jupyterapp: lessons are opened and closed with its commands, in one page load
               "--LabApp.expose_app_in_browser=True"]
        if os.getuid() == 0:
            cmd.append("--allow-root")
        self.proc = subprocess.Popen(cmd, env=env, stdout=self.log.open("w"), stderr=subprocess.STDOUT)
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise RuntimeError(f"JupyterLab exited with {self.proc.returncode}:\n{self.log.read_text()[-3000:]}")
            try:
                self.api("status")
                return
            except OSError:
                time.sleep(0.25)
        raise RuntimeError(f"JupyterLab did not answer within {timeout} s:\n{self.log.read_text()[-3000:]}")

    def stop(self) -> None:
        if self.proc is None or self.proc.poll() is not None:
            return
        try:
            req = urllib.request.Request(self.url("api/shutdown"), method="POST")
            urllib.request.urlopen(req, timeout=5).close()
            self.proc.wait(timeout=20)
        except (OSError, subprocess.TimeoutExpired):
            self.proc.terminate()
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()

    def kernel_for(self, notebook: str) -> "Kernel":
        for s in self.api("sessions"):
            if s["path"].endswith(notebook):
                return Kernel(self.runtime / f"kernel-{s['kernel']['id']}.json")
        raise AssertionError(f"no kernel session for {notebook!r}: {self.api('sessions')!r}")


class Kernel:
    """A second client of a notebook's kernel: evaluates expressions without touching its outputs."""

    def __init__(self, connection_file: Path) -> None:
        from jupyter_client import BlockingKernelClient

        self.client = BlockingKernelClient()
        self.client.load_connection_file(str(connection_file))
        self.client.start_channels()
        self.client.wait_for_ready(timeout=30)

    def run(self, code: str, timeout: float = 60.0) -> None:
        reply = self.client.execute_interactive(code, silent=True, store_history=False, timeout=timeout,
                                                output_hook=lambda msg: None)
        assert reply["content"]["status"] == "ok", reply["content"]

    def eval(self, expr: str, timeout: float = 60.0):
        """The value of ``expr`` in the kernel (its ``repr`` must be a Python literal)."""
        import ast

        reply = self.client.execute_interactive("", silent=True, store_history=False, timeout=timeout,
                                                user_expressions={"x": expr}, output_hook=lambda msg: None)
        res = reply["content"]["user_expressions"]["x"]
        assert res["status"] == "ok", f"{expr!r} failed in the kernel: {res!r}"
        return ast.literal_eval(res["data"]["text/plain"])

    def close(self) -> None:
        self.client.stop_channels()


@pytest.fixture(scope="session")
def shots_dir() -> Path:
    d = Path(os.environ.get("LABKIT_BROWSER_SHOTS") or tempfile.mkdtemp(prefix="labkit-browser-shots-"))
    d.mkdir(parents=True, exist_ok=True)
    print(f"\nbrowser tests: screenshots of failures go to {d}", file=sys.stderr)
    return d


@pytest.fixture(scope="session")
def lab(tmp_path_factory):
    if not CHROMIUM.exists():
        pytest.fail(f"{CHROMIUM} is missing: run `make system-deps` (installs Debian's chromium).")
    server = Lab(tmp_path_factory.mktemp("jupyterlab"))
    server.start()
    yield server
    server.stop()


@pytest.fixture(scope="session")
def browser_context(tmp_path_factory):
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        ctx = pw.chromium.launch_persistent_context(
            str(tmp_path_factory.mktemp("chromium-profile")), executable_path=str(CHROMIUM), headless=True,
            args=CHROMIUM_ARGS, viewport=VIEWPORT)
        yield ctx
        ctx.close()


@pytest.fixture(scope="session")
def page(browser_context, lab):
    """JupyterLab loaded once in the page (a fresh workspace)."""
    p = browser_context.pages[0] if browser_context.pages else browser_context.new_page()
    p.set_default_timeout(20_000)
    p.goto(lab.url("lab") + "&reset")
    p.wait_for_function("() => window.jupyterapp && window.jupyterapp.shell", timeout=90_000)
    p.evaluate("() => window.jupyterapp.restored")
    return p
