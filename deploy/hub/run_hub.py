"""Start JupyterHub for a labkit class (`make hub CLASS=class.csv`); the end-to-end test uses the same steps.

    .venv/bin/python deploy/hub/run_hub.py --class class.csv [--create-users] [--port 8000]

Checks that students can read the course and run its venv, optionally creates the class's
system users (home mode 0700), keeps the hub's state (database, cookie secret) in a root-only
folder and runs ``jupyterhub -f deploy/hub/jupyterhub_config.py``. Stop it with Ctrl-C: the
students' servers stop with it.
"""

from __future__ import annotations

import argparse
import os
import pwd
import secrets
import signal
import stat
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
COURSE = HERE.parents[1]
PROXY = HERE / "node_modules" / ".bin" / "configurable-http-proxy"
#: the students' environment (`make hub-deps`): a venv from a world-readable Python, labkit installed editable
VENV = HERE / "venv"


class HubSetupError(Exception):
    """The machine is not ready for the hub; the message says what to do."""


def blocked_for_others(path: Path) -> Path | None:
    """The first folder on the way to ``path`` that other users cannot enter (no o+x), else ``None``."""
    p = Path(path).resolve()
    for d in [*reversed(p.parents), p]:
        mode = os.stat(d).st_mode
        if stat.S_ISDIR(mode) and not mode & stat.S_IXOTH:
            return d
    return None


def check_course(course: Path = COURSE, venv: Path = VENV) -> None:
    """Students must be able to read the course and run its venv (they are other users than its owner)."""
    python = (venv / "bin" / "python").resolve()
    for need in (venv / "bin" / "jupyterhub-singleuser", course / "notebooks", course / "data", PROXY, python):
        if not need.exists():
            fix = "make hub-deps" if need != course / "notebooks" and need != course / "data" else "a complete clone"
            raise HubSetupError(f"{str(need)!r} is missing; run `{fix}` first.")
        d = blocked_for_others(need.parent if need.is_file() else need)
        if d is not None:
            raise HubSetupError(f"students cannot reach the course: {str(d)!r} is mode {stat.filemode(os.stat(d).st_mode)} "
                                "(no o+x). Put the course in a world-readable place (e.g. git clone into /srv/labkit) "
                                f"or `chmod o+x {d}`.")


def create_student(name: str, home_base: Path) -> pwd.struct_passwd:
    """A system user ``name`` with a private home ``home_base/name`` (mode 0700) and no login shell."""
    home = Path(home_base) / name
    subprocess.run(["useradd", "--create-home", "--home-dir", str(home), "--shell", "/usr/sbin/nologin",
                    "--user-group", "-K", "UMASK=077", name], check=True, capture_output=True, text=True)
    os.chmod(home, 0o700)
    return pwd.getpwnam(name)


def exposed_homes(names) -> list[str]:
    """The students whose home other users can read or enter (Debian's useradd makes homes 0755)."""
    out = []
    for name in names:
        home = Path(pwd.getpwnam(name).pw_dir)
        if home.is_dir() and os.stat(home).st_mode & 0o077:
            out.append(name)
    return out


def processes_of(uid: int) -> list[int]:
    """Process ids owned by ``uid`` (read from /proc)."""
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                if d.stat().st_uid == uid:
                    out.append(int(d.name))
            except FileNotFoundError:
                pass
    return out


def remove_student(name: str) -> None:
    """End the processes of the user ``name`` (by pid) and delete the user and their home."""
    try:
        uid = pwd.getpwnam(name).pw_uid
    except KeyError:
        return
    for _ in range(50):                 # killed processes take a moment to go; userdel refuses before
        pids = processes_of(uid)
        if not pids:
            break
        for pid in pids:
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        time.sleep(0.1)
    done = subprocess.run(["userdel", "--remove", name], capture_output=True, text=True)
    if done.returncode not in (0, 12):  # 12: the home was already gone
        raise HubSetupError(f"userdel {name} failed: {done.stderr.strip()}")


def hub_env(class_csv: Path, state: Path, password: str, *, ip: str = "127.0.0.1", port: int = 8000,
            internal_port: int = 8081, proxy_api_port: int = 8001, course: Path = COURSE) -> dict:
    """The environment ``jupyterhub_config.py`` reads."""
    return dict(os.environ, LABKIT_HUB_CLASS=str(Path(class_csv).resolve()), LABKIT_HUB_STATE=str(state),
                LABKIT_HUB_PASSWORD=password, LABKIT_HUB_IP=ip, LABKIT_HUB_PORT=str(port),
                LABKIT_HUB_INTERNAL_PORT=str(internal_port), LABKIT_HUB_PROXY_API_PORT=str(proxy_api_port),
                LABKIT_HUB_COURSE=str(course), LABKIT_HUB_VENV=str(VENV))


def hub_command() -> list[str]:
    return [str(VENV / "bin" / "jupyterhub"), "-f", str(HERE / "jupyterhub_config.py")]


def prepare_state(state: Path) -> Path:
    state.mkdir(parents=True, exist_ok=True)
    os.chmod(state, 0o700)
    return state


def main(argv=None) -> int:
    sys.path.insert(0, str(COURSE))
    from labkit.instructor.handout import read_class_list
    from labkit.errors import LabkitError

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--class", dest="class_csv", required=True, help="class list CSV (a student_id column)")
    ap.add_argument("--create-users", action="store_true", help="create missing students as system users")
    ap.add_argument("--home-base", default="/home", help="where --create-users puts homes (default /home)")
    ap.add_argument("--ip", default="127.0.0.1", help="address to serve on (default 127.0.0.1; 0.0.0.0 for the lab)")
    ap.add_argument("--port", type=int, default=8000)
    ap.add_argument("--state", default=str(HERE / "state"), help="hub database and cookie secret (root only)")
    ap.add_argument("--password", default=os.environ.get("LABKIT_HUB_PASSWORD"),
                    help="shared student password (default $LABKIT_HUB_PASSWORD, else a random one is printed)")
    args = ap.parse_args(argv)
    try:
        ids = read_class_list(args.class_csv)
        check_course()
        missing = []
        for sid in ids:
            try:
                pwd.getpwnam(sid)
            except KeyError:
                missing.append(sid)
        if missing and not args.create_users:
            raise HubSetupError(f"{len(missing)} student(s) are not system users ({missing[:3]!r}...); "
                                "pass --create-users (HUB_ARGS=--create-users) or create them yourself.")
        for sid in missing:
            create_student(sid, Path(args.home_base))
        exposed = exposed_homes(ids)
        if exposed:
            raise HubSetupError(f"{len(exposed)} student home(s) can be read by other students ({exposed[:3]!r}...); "
                                "make them private first: chmod 700 /home/<student> for each.")
    except (HubSetupError, LabkitError, subprocess.CalledProcessError) as exc:
        print(f"make hub: error: {exc}", file=sys.stderr)
        return 2
    password = args.password or secrets.token_urlsafe(9)
    state = prepare_state(Path(args.state))
    print(f"class hub for {len(ids)} students on http://{args.ip}:{args.port}/ (shared password: {password})")
    env = hub_env(Path(args.class_csv), state, password, ip=args.ip, port=args.port)
    os.execvpe(hub_command()[0], hub_command(), env)
    return 0  # pragma: no cover


if __name__ == "__main__":
    sys.exit(main())
