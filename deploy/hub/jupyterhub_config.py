# JupyterHub for one labkit class: `make hub CLASS=class.csv` (deploy/hub/run_hub.py sets the
# LABKIT_HUB_* variables below and starts `jupyterhub -f deploy/hub/jupyterhub_config.py`).
#
# * the course (this repository, and deploy/hub/venv: labkit, JupyterLab) is installed once and read by everyone; students cannot write it;
# * each student of the class list is a system user; their single-user server runs as them
#   (LocalProcessSpawner), so Unix permissions keep students apart (homes are mode 0700);
# * start-singleuser runs as the student before the server: `labkit lessons update` creates their
#   working copy ~/work from the course's notebooks/ on first login and later brings new lesson
#   versions in without overwriting their work; ~/data links to the course's read-only data/.
#
# For a real server change the authenticator (see README.md): a shared password lets anyone who
# knows it log in as any student.
import os
from pathlib import Path

from labkit.instructor.handout import read_class_list

c = get_config()  # noqa: F821  (provided by JupyterHub when it loads this file)

HERE = Path(__file__).resolve().parent
COURSE = Path(os.environ.get("LABKIT_HUB_COURSE", HERE.parents[1]))
VENV = Path(os.environ.get("LABKIT_HUB_VENV", HERE / "venv"))
STATE = Path(os.environ.get("LABKIT_HUB_STATE", HERE / "state"))

# --- network: the public proxy port; the hub and the proxy's API stay on loopback
c.JupyterHub.ip = os.environ.get("LABKIT_HUB_IP", "127.0.0.1")
c.JupyterHub.port = int(os.environ.get("LABKIT_HUB_PORT", "8000"))
c.JupyterHub.hub_ip = "127.0.0.1"
c.JupyterHub.hub_port = int(os.environ.get("LABKIT_HUB_INTERNAL_PORT", "8081"))
c.ConfigurableHTTPProxy.api_url = f"http://127.0.0.1:{os.environ.get('LABKIT_HUB_PROXY_API_PORT', '8001')}"
c.ConfigurableHTTPProxy.command = [str(HERE / "node_modules" / ".bin" / "configurable-http-proxy")]
c.ConfigurableHTTPProxy.pid_file = str(STATE / "proxy.pid")

# --- the hub's own state (database, cookie secret): root only
c.JupyterHub.db_url = f"sqlite:///{STATE / 'jupyterhub.sqlite'}"
c.JupyterHub.cookie_secret_file = str(STATE / "jupyterhub_cookie_secret")

# --- who may log in: the class list (+ the instructor as admin)
c.Authenticator.allowed_users = set(read_class_list(os.environ["LABKIT_HUB_CLASS"]))
c.JupyterHub.authenticator_class = "shared-password"
c.SharedPasswordAuthenticator.user_password = os.environ["LABKIT_HUB_PASSWORD"]
if os.environ.get("LABKIT_HUB_ADMIN"):
    c.Authenticator.admin_users = {os.environ["LABKIT_HUB_ADMIN"]}
    c.SharedPasswordAuthenticator.admin_password = os.environ["LABKIT_HUB_ADMIN_PASSWORD"]

# --- each student's server: their own system user, the course's venv, their working copy
c.JupyterHub.spawner_class = "localprocess"
c.Spawner.cmd = [str(HERE / "start-singleuser")]
c.Spawner.notebook_dir = "~"
c.Spawner.default_url = "/lab/tree/work"
c.Spawner.environment = {
    "LABKIT_COURSE": str(COURSE),
    "LABKIT_VENV": str(VENV),
    "LABKIT_STUDENT_ID": lambda spawner: spawner.user.name,   # results.json's student_id
    "MPLBACKEND": "module://matplotlib_inline.backend_inline",
}
c.Spawner.http_timeout = 90
c.Spawner.start_timeout = 120
c.JupyterHub.cleanup_servers = True   # stopping the hub stops every student's server
