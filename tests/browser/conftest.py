"""JupyterLab and headless Chromium for the browser tests (marker ``browser``).

* ``lab``: one JupyterLab for the whole run, **shared by every pytest-xdist worker** that runs
  browser tests (the first one to need it starts it, as ``make lab`` does, through
  ``scripts/lab.py``; the last one done stops it; a lock file in the run's shared temporary folder
  decides). Its config, runtime, settings and workspaces folders are in that temporary folder; it
  serves that folder, a random token on a free port.
* ``course``: this worker's own copy of ``notebooks/`` with ``data/`` next to it (as ``../data``
  in the notebooks expects), inside the served folder: lessons run by different workers never
  share a ``results.json`` or a ``runs/`` folder.
* ``page``: Debian's ``/usr/bin/chromium`` driven by Playwright (the wheel's own driver; no
  browser is downloaded), 1366 x 768, a new empty profile; JupyterLab loaded once, in a workspace
  of this worker's own. ``fresh_page``: a second page, JupyterLab loaded there on its own, where
  saved lessons are reopened.
* :class:`Kernel`: asks a notebook's kernel for values directly (jupyter_client on the
  kernel's connection file), so the browser's outputs are left alone.

``tests/conftest.py`` spreads the lessons over :data:`BROWSER_GROUPS` xdist groups (a page each),
so two lessons run at once while the other workers run the rest of the suite.

Screenshots of failures go to ``$LABKIT_BROWSER_SHOTS`` (default: a new temporary folder);
the folder is printed at the start of the run and each screenshot's path with its failure.
"""

from __future__ import annotations

import contextlib
import fcntl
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


def _lines_until(proc: subprocess.Popen, last, timeout: float) -> list[str]:
    """The lines ``proc`` prints (stdout) up to the first for which ``last(line)`` holds."""
    import threading

    lines: list[str] = []
    done = threading.Event()

    def read():
        for line in proc.stdout:
            lines.append(line.rstrip("\n"))
            if last(lines[-1]):
                break
        done.set()

    threading.Thread(target=read, daemon=True).start()
    done.wait(timeout)
    return list(lines)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Lab:
    """A running JupyterLab: ``url(path)``, ``api(path)`` and the folders it uses.

    Started by one worker (:meth:`start`) and described in ``home/server.json``, from which
    the other workers attach (:meth:`attach`)."""

    def __init__(self, home: Path, port: int | None = None, token: str | None = None) -> None:
        self.home = home
        self.runtime = home / "runtime"
        self.port = port or _free_port()
        self.token = token or secrets.token_hex(16)
        self.proc: subprocess.Popen | None = None
        self.log = home / ".jupyterlab.log"
        self.printed: list[str] = []
        self.address = ""

    @classmethod
    def attach(cls, home: Path) -> "Lab":
        info = json.loads((home / "server.json").read_text())
        lab = cls(home, info["port"], info["token"])
        lab.printed, lab.address = info["printed"], info["address"]
        return lab

    def url(self, path: str = "lab") -> str:
        return f"http://127.0.0.1:{self.port}/{path}?token={self.token}"

    def api(self, path: str):
        return self.get(f"api/{path}")

    def get(self, path: str):
        """The JSON the server answers at ``path`` (``api/sessions``, ``lab/api/settings/...``)."""
        with urllib.request.urlopen(self.url(path), timeout=10) as r:
            return json.loads(r.read())

    def delete(self, path: str) -> None:
        req = urllib.request.Request(self.url(f"api/{path}"), method="DELETE")
        urllib.request.urlopen(req, timeout=10).close()

    def course(self, name: str) -> "Course":
        """A copy of the course (notebooks/ and data/) served as ``name/notebooks``."""
        return Course(self, name)

    def start(self, timeout: float = 90.0) -> None:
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
        # started as `make lab` starts it (scripts/lab.py: JupyterLab's log in a file, the address
        # with its token as the last line printed), with the test profile's options as LAB_ARGS
        cmd = [sys.executable, str(ROOT / "scripts" / "lab.py"), str(self.home), "--no-browser",
               f"--port={self.port}", "--ServerApp.ip=127.0.0.1", f"--IdentityProvider.token={self.token}",
               f"--LabApp.user_settings_dir={settings}", f"--LabApp.workspaces_dir={self.home / 'workspaces'}",
               "--LabApp.news_url=None", "--LabApp.check_for_updates_class=jupyterlab.NeverCheckForUpdate",
               "--ServerApp.port_retries=0",
               # window.jupyterapp: lessons are opened and closed with its commands, in one page load
               "--LabApp.expose_app_in_browser=True"]
        if os.getuid() == 0:
            cmd.append("--allow-root")
        launcher_log = self.home / "launcher.log"
        self.proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=launcher_log.open("w"), text=True,
                                     start_new_session=True)   # outlives the worker that started it
        printed = _lines_until(self.proc, lambda line: line.startswith("http"), timeout)
        if not printed or not printed[-1].startswith("http"):
            raise RuntimeError(f"`make lab`'s launcher printed {printed!r}, no address:\n"
                               f"{launcher_log.read_text()[-2000:]}\n"
                               f"{self.log.read_text()[-3000:] if self.log.exists() else ''}")
        self.printed, self.address = printed, printed[-1]
        self.api("status")
        (self.home / "server.json").write_text(json.dumps(
            {"port": self.port, "token": self.token, "printed": self.printed, "address": self.address,
             "launcher_pid": self.proc.pid}))

    def stop(self) -> None:
        """Shut the server down (from any worker: over its REST API), then wait until it is gone."""
        try:
            req = urllib.request.Request(self.url("api/shutdown"), method="POST")
            urllib.request.urlopen(req, timeout=5).close()
        except OSError:
            pass
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline:
            if self.proc is not None and self.proc.poll() is not None:
                return                      # the launcher exits with JupyterLab
            try:
                self.api("status")
            except OSError:
                if self.proc is None:
                    return
            time.sleep(0.2)
        pid = json.loads((self.home / "server.json").read_text())["launcher_pid"]
        with contextlib.suppress(ProcessLookupError):
            os.kill(pid, 15)

    def kernel_for(self, notebook: str) -> "Kernel":
        """The kernel of the session whose notebook path is ``notebook`` (relative to the served folder)."""
        for s in self.api("sessions"):
            if s["path"] == notebook:
                return Kernel(self.runtime / f"kernel-{s['kernel']['id']}.json")
        raise AssertionError(f"no kernel session for {notebook!r}: {self.api('sessions')!r}")


class Course:
    """One worker's copy of the course inside the served folder: ``path(name)`` is a lesson's path there."""

    def __init__(self, lab: Lab, name: str) -> None:
        self.lab, self.name = lab, name
        base = lab.home / name
        self.notebooks = base / "notebooks"
        if not self.notebooks.exists():
            shutil.copytree(ROOT / "notebooks", self.notebooks,
                            ignore=shutil.ignore_patterns("runs", ".ipynb_checkpoints", "results.json"))
            shutil.copytree(ROOT / "data", base / "data")

    def path(self, notebook: str) -> str:
        return f"{self.name}/notebooks/{notebook}"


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


@contextlib.contextmanager
def _locked(path: Path):
    with open(path, "a+") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


def _shared_dir(tmp_path_factory, worker_id: str) -> Path:
    """The run's temporary folder every xdist worker sees (pytest-xdist's documented recipe)."""
    base = tmp_path_factory.getbasetemp()
    return base if worker_id == "master" else base.parent


@pytest.fixture(scope="session")
def lab(tmp_path_factory, worker_id):
    """The run's one JupyterLab, started by the first worker to need it, stopped by the last one."""
    if not CHROMIUM.exists():
        pytest.fail(f"{CHROMIUM} is missing: run `make system-deps` (installs Debian's chromium).")
    shared = _shared_dir(tmp_path_factory, worker_id)
    home = shared / "jupyterlab"
    users = shared / "jupyterlab-users"
    with _locked(shared / "jupyterlab.lock"):
        if (home / "server.json").exists():
            server = Lab.attach(home)
        else:
            home.mkdir(exist_ok=True)
            server = Lab(home)
            server.start()
        users.write_text(str(int(users.read_text() or 0) + 1 if users.exists() else 1))
    yield server
    with _locked(shared / "jupyterlab.lock"):
        left = int(users.read_text()) - 1
        users.write_text(str(left))
        if left == 0:
            server.stop()
            (home / "server.json").unlink()


@pytest.fixture(scope="session")
def course(lab, worker_id):
    """This worker's copy of the course, in the served folder."""
    return lab.course(f"course-{worker_id}")


@pytest.fixture(scope="session")
def browser_context(tmp_path_factory):
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        ctx = pw.chromium.launch_persistent_context(
            str(tmp_path_factory.mktemp("chromium-profile")), executable_path=str(CHROMIUM), headless=True,
            args=CHROMIUM_ARGS, viewport=VIEWPORT)
        yield ctx
        ctx.close()


def _load_lab(p, url: str):
    p.set_default_timeout(20_000)
    p.goto(url)
    p.wait_for_function("() => window.jupyterapp && window.jupyterapp.shell", timeout=90_000)
    p.evaluate("() => window.jupyterapp.restored")
    return p


@pytest.fixture(scope="session")
def page(browser_context, lab, worker_id):
    """JupyterLab loaded once in the page (a fresh workspace of this worker's own)."""
    p = browser_context.pages[0] if browser_context.pages else browser_context.new_page()
    return _load_lab(p, lab.url(f"lab/workspaces/{worker_id}") + "&reset")


@pytest.fixture(scope="session")
def fresh_page(browser_context, lab, worker_id):
    """A second page with JupyterLab loaded on its own (its own workspace), where saved lessons are
    reopened: as after a reload, no widget model of theirs is in this page's memory."""
    return _load_lab(browser_context.new_page(), lab.url(f"lab/workspaces/{worker_id}-reopened") + "&reset")
