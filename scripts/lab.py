"""``make lab``: JupyterLab on the student's working copy; its address, with the token, is the last line.

Usage: ``python scripts/lab.py WORK_DIR [JUPYTER LAB OPTIONS ...]`` (the Makefile passes
``--allow-root`` when run as root and then ``$(LAB_ARGS)``).

JupyterLab's own log goes to ``WORK_DIR/.jupyterlab.log`` (printed), not to the terminal, so the
terminal ends with one line to open in a browser::

    JupyterLab serves work/ (its log: work/.jupyterlab.log). Stop it with Ctrl-C.
    Open this address in your browser:
    http://localhost:8888/lab?token=0d6c...

The port is JupyterLab's (8888, or the next free one); the token is new at every start unless
given (``make lab LAB_ARGS="--port=8890 --IdentityProvider.token=my-secret"``). A browser is
opened only where there is a display to open it on. Ctrl-C (or SIGTERM) stops the server; the
exit code is JupyterLab's.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

#: seconds to wait for JupyterLab to report its address
START_TIMEOUT_S = 120.0


def lab_url(info: dict) -> str:
    """The address to open for a running server (an entry of ``list_running_servers``)."""
    url = info["url"]
    url = url if url.endswith("/") else url + "/"
    token = info.get("token") or ""
    return f"{url}lab?token={token}" if token else f"{url}lab"


def has_display(env=os.environ) -> bool:
    """True where a browser can open a window (X11, Wayland, macOS, Windows)."""
    return bool(env.get("DISPLAY") or env.get("WAYLAND_DISPLAY")) or sys.platform in ("darwin", "win32")


def command(work: Path, extra: list[str], env=os.environ) -> list[str]:
    cmd = [sys.executable, "-m", "jupyter", "lab", f"--notebook-dir={work}"]
    if not has_display(env) and not any(a.startswith(("--browser", "--ServerApp.open_browser")) for a in extra):
        cmd.append("--no-browser")   # no "No web browser found" on a server or in CI
    return cmd + extra


def wait_for_address(proc: subprocess.Popen, timeout: float = START_TIMEOUT_S) -> str | None:
    """The server's address once it has written its runtime file (in Jupyter's runtime folder,
    ``$JUPYTER_RUNTIME_DIR`` if set); None if it exited or did not start in time."""
    from jupyter_server.serverapp import list_running_servers

    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            return None
        for info in list_running_servers():
            if info.get("pid") == proc.pid:
                return lab_url(info)
        time.sleep(0.2)
    return None


def main(argv: list[str]) -> int:
    if not argv:
        print("usage: python scripts/lab.py WORK_DIR [jupyter lab options]", file=sys.stderr)
        return 2
    work, extra = Path(argv[0]), argv[1:]
    if not work.is_dir():
        print(f"make lab: the working copy {str(work)!r} does not exist; run `make update` first.", file=sys.stderr)
        return 2
    log_path = work / ".jupyterlab.log"
    with open(log_path, "w") as log:
        proc = subprocess.Popen(command(work, extra), stdout=log, stderr=subprocess.STDOUT,
                                stdin=subprocess.DEVNULL, start_new_session=True)
    try:
        url = wait_for_address(proc)
        if url is None:
            code = proc.poll()
            tail = "".join(log_path.read_text(errors="replace").splitlines(keepends=True)[-15:])
            print(f"{tail}\nmake lab: JupyterLab {'exited with code ' + str(code) if code is not None else 'did not start'}"
                  f" (its log above, all of it in {str(log_path)!r}).", file=sys.stderr)
            if code is None:
                proc.terminate()
            return code or 1
        print(f"JupyterLab serves {work}/ (its log: {log_path}). Stop it with Ctrl-C.")
        print("Open this address in your browser:")
        print(url, flush=True)
        signal.signal(signal.SIGTERM, lambda *_: proc.terminate())
        return proc.wait()
    except KeyboardInterrupt:
        proc.terminate()             # its own session: Ctrl-C reached only us; SIGTERM shuts it down cleanly
        try:
            return proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
            return proc.wait()
    finally:
        if proc.poll() is None:
            proc.terminate()
            proc.wait(timeout=20)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
