"""A real class hub on 127.0.0.1 for tests and the memory benchmark (deploy/hub/ as `make hub` runs it).

:class:`ClassHub` creates throwaway system users (private homes under a temporary folder), starts
JupyterHub with deploy/hub/jupyterhub_config.py on free loopback ports, logs students in through
the hub's REST API, starts their servers, runs code in their kernels over the Jupyter kernel
websocket, measures their servers' memory, and on exit stops the hub (and with it every
student's server), ends what is left of the users' processes by pid and deletes the users.
"""

from __future__ import annotations

import asyncio
import importlib.util
import json
import os
import secrets
import shutil
import signal
import socket
import subprocess
import tempfile
import time
import urllib.error
import urllib.request
import uuid
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
HUB_DIR = ROOT / "deploy" / "hub"


def load_run_hub():
    spec = importlib.util.spec_from_file_location("labkit_run_hub", HUB_DIR / "run_hub.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def unreachable_checkout() -> str | None:
    """Why the students' uids cannot use this checkout (a folder on its path without o+x), else ``None``.

    The hub runs each student as their own system user, so the course and its venv must be
    reachable by other users; a clone under a private folder (``/root``) cannot host a class.
    """
    d = load_run_hub().blocked_for_others(ROOT)
    return None if d is None else f"the checkout is under {str(d)!r}, which other users cannot enter (no o+x)"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def pss_kib(pid: int) -> tuple[int, int, int]:
    """(RSS, PSS, USS) [KiB] of one process, from /proc/PID/smaps_rollup.

    PSS splits shared pages between the processes sharing them; USS (private pages only) is
    what one more student adds to a class whose libraries are already loaded.
    """
    got = {}
    with open(f"/proc/{pid}/smaps_rollup") as f:
        for line in f:
            key, _, rest = line.partition(":")
            if key in ("Rss", "Pss", "Private_Clean", "Private_Dirty"):
                got[key] = int(rest.split()[0])
    return got.get("Rss", 0), got.get("Pss", 0), got.get("Private_Clean", 0) + got.get("Private_Dirty", 0)


class ClassHub:
    """A running hub for ``n`` throwaway students (a context manager)."""

    def __init__(self, n: int = 3, *, timeout: float = 90.0) -> None:
        self.run_hub = load_run_hub()
        self.tag = secrets.token_hex(3)
        self.students = [f"lk{self.tag}-s{k + 1}" for k in range(n)]
        self.password = secrets.token_urlsafe(12)
        self.timeout = timeout
        self.proc: subprocess.Popen | None = None
        self.created: list[str] = []
        self.tokens: dict[str, str] = {}

    # --- setup / teardown -----------------------------------------------------------
    def __enter__(self) -> "ClassHub":
        self.run_hub.check_course()
        self.base = Path(tempfile.mkdtemp(prefix=f"labkit-hub-{self.tag}-"))
        os.chmod(self.base, 0o755)                   # homes below are 0700 each
        self.homes = self.base / "home"
        self.homes.mkdir(mode=0o755)
        self.instructor = self.base / "instructor"   # root only: keys, submissions, grades
        self.instructor.mkdir(mode=0o700)
        self.class_csv = self.instructor / "class.csv"
        self.class_csv.write_text("student_id\n" + "\n".join(self.students) + "\n")
        try:
            for name in self.students:
                self.created.append(name)
                self.run_hub.create_student(name, self.homes)
            self.port = free_port()
            state = self.run_hub.prepare_state(self.base / "state")
            env = self.run_hub.hub_env(self.class_csv, state, self.password, port=self.port,
                                       internal_port=free_port(), proxy_api_port=free_port())
            self.log = open(self.base / "hub.log", "w")
            self.proc = subprocess.Popen(self.run_hub.hub_command(), env=env, cwd=state, stdout=self.log,
                                         stderr=subprocess.STDOUT, start_new_session=True)
            self._wait(lambda: self.api("GET", "/hub/api/")[0] == 200, "the hub to answer")
        except BaseException:
            self.__exit__(None, None, None)
            raise
        return self

    def __exit__(self, *exc) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)     # the hub stops the students' servers and the proxy
            try:
                self.proc.wait(30)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait(10)
        if self.proc is not None:
            # the proxy runs in the hub's session: end any of it that is left, by pid
            for pid in self._session_pids(self.proc.pid):
                os.kill(pid, signal.SIGKILL)
            self.log.close()
        problems = []
        for name in self.created:
            try:
                self.run_hub.remove_student(name)
            except Exception as e:  # every user is tried; the failures are raised together
                problems.append(str(e))
        shutil.rmtree(self.base, ignore_errors=True)
        if problems:
            raise RuntimeError("cleanup left users behind: " + "; ".join(problems))

    @staticmethod
    def _session_pids(sid: int) -> list[int]:
        out = []
        for d in Path("/proc").iterdir():
            if d.name.isdigit():
                try:
                    if os.getsid(int(d.name)) == sid:
                        out.append(int(d.name))
                except (ProcessLookupError, PermissionError):
                    pass
        return out

    def hub_log(self) -> str:
        return (self.base / "hub.log").read_text(errors="replace")[-4000:]

    def _wait(self, ok, what: str, timeout: float | None = None) -> None:
        end = time.monotonic() + (timeout or self.timeout)
        while time.monotonic() < end:
            if self.proc is not None and self.proc.poll() is not None:
                raise RuntimeError(f"the hub exited (code {self.proc.returncode}) waiting for {what}:\n{self.hub_log()}")
            try:
                if ok():
                    return
            except (urllib.error.URLError, ConnectionError, OSError):
                pass
            time.sleep(0.3)
        raise TimeoutError(f"timed out waiting for {what}:\n{self.hub_log()}")

    # --- REST ------------------------------------------------------------------------
    def api(self, method: str, path: str, body=None, token: str | None = None) -> tuple[int, object]:
        req = urllib.request.Request(f"http://127.0.0.1:{self.port}{path}", method=method,
                                     data=None if body is None else json.dumps(body).encode())
        if token:
            req.add_header("Authorization", f"token {token}")
        if body is not None:
            req.add_header("Content-Type", "application/json")
        try:
            with urllib.request.urlopen(req, timeout=30) as r:
                raw = r.read()
                return r.status, json.loads(raw) if raw else None
        except urllib.error.HTTPError as e:
            return e.code, e.read().decode(errors="replace")

    def login(self, name: str, password: str | None = None) -> tuple[int, object]:
        """Log in through the REST API (username + password in the body) and get an API token."""
        code, doc = self.api("POST", f"/hub/api/users/{name}/tokens",
                             {"auth": {"username": name, "password": password or self.password},
                              "note": "labkit e2e test"})
        if code in (200, 201):
            self.tokens[name] = doc["token"]
        return code, doc

    def start_servers(self, names) -> None:
        for n in names:
            code, doc = self.api("POST", f"/hub/api/users/{n}/server", {}, token=self.tokens[n])
            assert code in (201, 202), f"starting {n}'s server: HTTP {code} {doc}\n{self.hub_log()}"
        for n in names:
            self._wait(lambda n=n: self.api("GET", f"/hub/api/users/{n}", token=self.tokens[n])[1]
                       ["servers"].get("", {}).get("ready"), f"{n}'s server")

    def memory_kib(self, name: str) -> tuple[int, int, int]:
        """(RSS, PSS, USS) [KiB] summed over every process of the student (their server and kernels)."""
        import pwd

        total = [0, 0, 0]
        for pid in self.run_hub.processes_of(pwd.getpwnam(name).pw_uid):
            try:
                total = [a + b for a, b in zip(total, pss_kib(pid))]
            except FileNotFoundError:
                continue
        return tuple(total)

    def user_api(self, name: str, method: str, path: str, body=None):
        return self.api(method, f"/user/{name}/api{path}", body, token=self.tokens[name])

    def notebook_code(self, name: str, notebook: str) -> list[str]:
        """The code cells of ``notebook`` in the student's space, read through their server."""
        code, nb = self.user_api(name, "GET", f"/contents/{notebook}")
        assert code == 200, f"{name}: {notebook} not in their space: {nb}"
        return [c["source"] for c in nb["content"]["cells"] if c["cell_type"] == "code"]

    # --- kernels ---------------------------------------------------------------------
    def open_kernel(self, name: str, notebook: str) -> "Kernel":
        code, doc = self.user_api(name, "POST", "/sessions",
                                  {"path": notebook, "type": "notebook", "name": Path(notebook).name,
                                   "kernel": {"name": "python3"}})
        assert code in (200, 201), f"{name}: new session for {notebook}: HTTP {code} {doc}"
        return Kernel(self, name, doc["kernel"]["id"])


class Kernel:
    """One kernel of a student's server, driven over its websocket (Jupyter messaging protocol 5.3)."""

    def __init__(self, hub: ClassHub, user: str, kernel_id: str) -> None:
        self.hub, self.user, self.id = hub, user, kernel_id
        self.session = uuid.uuid4().hex

    async def _execute(self, codes: list[str], timeout: float) -> list[dict]:
        from tornado.httpclient import HTTPRequest
        from tornado.websocket import websocket_connect

        url = f"ws://127.0.0.1:{self.hub.port}/user/{self.user}/api/kernels/{self.id}/channels"
        ws = await websocket_connect(HTTPRequest(url, headers={"Authorization": f"token {self.hub.tokens[self.user]}"}))
        out = []
        try:
            for code in codes:
                msg_id = uuid.uuid4().hex
                ws.write_message(json.dumps({
                    "header": {"msg_id": msg_id, "username": self.user, "session": self.session,
                               "msg_type": "execute_request", "version": "5.3"},
                    "parent_header": {}, "metadata": {}, "channel": "shell", "buffers": [],
                    "content": {"code": code, "silent": False, "store_history": True, "user_expressions": {},
                                "allow_stdin": False, "stop_on_error": True}}))
                res = {"code": code, "stdout": "", "error": None, "status": None}
                idle = False
                while res["status"] is None or not idle:
                    raw = await asyncio.wait_for(ws.read_message(), timeout)
                    if raw is None:
                        raise ConnectionError(f"{self.user}'s kernel websocket closed")
                    msg = json.loads(raw)
                    if msg.get("parent_header", {}).get("msg_id") != msg_id:
                        continue
                    t, c = msg["msg_type"], msg["content"]
                    if t == "stream" and c.get("name") == "stdout":
                        res["stdout"] += c["text"]
                    elif t == "error":
                        res["error"] = f"{c['ename']}: {c['evalue']}"
                    elif t == "execute_reply":
                        res["status"] = c["status"]
                    elif t == "status" and c["execution_state"] == "idle":
                        idle = True
                out.append(res)
                if res["status"] != "ok":
                    break
        finally:
            ws.close()
        return out

    def execute(self, codes: list[str], timeout: float = 60.0) -> list[dict]:
        """Run each code in turn (stops at the first error); per code: stdout, error, status."""
        return asyncio.run(self._execute(codes, timeout))
