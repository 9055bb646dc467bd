"""A JupyterLab server on the loopback and headless Chromium driving it (Selenium over chromium-driver).

Used by ``tests/test_lab_browser.py`` (one notebook, its widget moved in the page) and by
``benchmarks/screenshots.py`` (the widgets' pictures in ``docs/img/``). The server runs the project's own
``jupyter lab`` as ``make lab`` does -- the prebuilt widget and plotly extensions of the installed
wheels, no ``jupyter lab build`` -- with its settings, workspaces, runtime and user data in a temporary folder (so
a user's own kernel named ``python3`` does not stand in for the project's);
the browser reaches only the loopback (every other host name resolves to nothing).
"""
from __future__ import annotations

import json
import os
import secrets
import shutil
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import nbformat

PROJECT = Path(__file__).resolve().parents[1]
PACKAGES = "chromium chromium-driver"          # the Debian packages the browser tests need


def tools() -> tuple[str, str] | str:
    """(chromium, chromedriver), or why not: the missing tool and what to install."""
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    driver = shutil.which("chromedriver")
    if chromium is None or driver is None:
        missing = " and ".join(n for n, p in (("chromium", chromium), ("chromedriver", driver)) if p is None)
        return f"{missing} not installed (apt-get install -y {PACKAGES})"
    try:
        import selenium  # noqa: F401
    except ImportError:
        return "selenium not installed (pip install -r requirements.txt)"
    return chromium, driver


def notebook(path: Path, *sources: str) -> Path:
    nbformat.write(nbformat.v4.new_notebook(cells=[nbformat.v4.new_code_cell(s) for s in sources],
                                            metadata={"kernelspec": {"name": "python3", "language": "python",
                                                                     "display_name": "Python 3"}}), path)
    return path


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Lab:
    """``jupyter lab`` serving ``root`` on 127.0.0.1 with a token (started here, :meth:`wait` for it); the
    kernels import this checkout."""

    def __init__(self, root: Path, scratch: Path):
        self.root, self.scratch = Path(root), Path(scratch)
        self.port, self.token = _free_port(), secrets.token_hex(16)
        config = self.scratch / "config"
        (config / "labconfig").mkdir(parents=True, exist_ok=True)
        # no announcements or update checks (nothing to fetch, no pop-up over the widgets)
        (config / "labconfig" / "page_config.json").write_text(json.dumps({"disabledExtensions": {
            "@jupyterlab/apputils-extension:announcements": True}}))
        env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(PROJECT), os.environ.get("PYTHONPATH", "")]),
                   OMP_NUM_THREADS="1", MPLBACKEND="Agg", JUPYTER_CONFIG_DIR=str(config),
                   JUPYTER_RUNTIME_DIR=str(self.scratch / "runtime"), JUPYTER_DATA_DIR=str(self.scratch / "data"),
                   JUPYTERLAB_SETTINGS_DIR=str(self.scratch / "settings"),
                   JUPYTERLAB_WORKSPACES_DIR=str(self.scratch / "workspaces"))
        cmd = [sys.executable, "-m", "jupyterlab", "--no-browser", f"--port={self.port}", "--port-retries=0",
               "--ServerApp.ip=127.0.0.1", f"--IdentityProvider.token={self.token}",
               f"--ServerApp.root_dir={self.root}", "--ServerApp.terminals_enabled=False",
               "--ServerApp.jpserver_extensions={'jupyter_lsp': False, 'jupyter_server_terminals': False}",
               "--LabApp.check_for_updates_class=jupyterlab.NeverCheckForUpdate",
               "--LabApp.expose_app_in_browser=True", "--KernelManager.shutdown_wait_time=1"]
        if hasattr(os, "geteuid") and os.geteuid() == 0:
            cmd.append("--allow-root")
        self.log = open(self.scratch / "lab.log", "w")
        self.proc = subprocess.Popen(cmd, cwd=self.root, env=env, stdout=self.log, stderr=subprocess.STDOUT,
                                     start_new_session=True)

    def _api(self, path: str, body: dict | None = None):
        data = None if body is None else json.dumps(body).encode()
        req = urllib.request.Request(f"{self.base}/api/{path}", data=data, method="GET" if body is None else "POST",
                                     headers={"Authorization": f"token {self.token}",
                                              "Content-Type": "application/json"})
        with urllib.request.urlopen(req, timeout=10) as r:
            return json.load(r)

    def wait(self, timeout: float = 60.0) -> Lab:
        """Until the server answers."""
        deadline = time.monotonic() + timeout
        while True:
            try:
                self._api("status")
                return self
            except OSError as err:
                if self.proc.poll() is not None or time.monotonic() > deadline:
                    self.close()
                    log = (self.scratch / "lab.log").read_text()[-3000:]
                    raise RuntimeError(f"JupyterLab did not start:\n{log}") from err
                time.sleep(0.2)

    def open_session(self, name: str) -> None:
        """Start the kernel of notebook ``name`` now, while the browser loads the page (which joins it)."""
        self._api("sessions", dict(path=name, name=name, type="notebook", kernel=dict(name="python3")))

    @property
    def base(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def url(self, name: str) -> str:
        return f"{self.base}/doc/tree/{name}?token={self.token}&reset"

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self.log.close()


def browser(chromium: str, driver: str, profile: Path, width: int = 1280, height: int = 900):
    """Headless Chromium under Selenium, reaching only the loopback."""
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    opts = webdriver.ChromeOptions()
    opts.binary_location = chromium
    for arg in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage", "--no-first-run",
                f"--user-data-dir={profile}", f"--window-size={width},{height}", "--hide-scrollbars",
                "--host-resolver-rules=MAP * ~NOTFOUND, EXCLUDE 127.0.0.1"):
        opts.add_argument(arg)
    return webdriver.Chrome(options=opts, service=Service(executable_path=driver))


# the open notebook's kernel is up and waiting (the lab runs with expose_app_in_browser)
KERNEL_IDLE = """const w = window.jupyterapp && window.jupyterapp.shell.currentWidget;
const k = w && w.sessionContext && w.sessionContext.session && w.sessionContext.session.kernel;
return Boolean(k) && k.status === 'idle';"""


def wait_for(driver, script: str, timeout: float = 30.0, what: str = "the page"):
    """Poll ``script`` (JavaScript returning a value) until it is truthy; its value."""
    deadline = time.monotonic() + timeout
    while True:
        value = driver.execute_script(script)
        if value:
            return value
        if time.monotonic() > deadline:
            raise TimeoutError(f"waited {timeout:.0f} s for {what}")
        time.sleep(0.1)


def run_all(driver, lab: Lab, name: str, outputs: int = 1, timeout: float = 60.0) -> None:
    """Open ``name`` in the lab, wait for its kernel, run its cells from the keyboard (Shift+Enter on each)
    and wait until ``outputs`` live plotly widgets have drawn their SVG."""
    from selenium.webdriver.common.by import By
    from selenium.webdriver.common.keys import Keys

    driver.get(lab.url(name))
    wait_for(driver, KERNEL_IDLE, timeout, "the kernel")
    driver.find_elements(By.CSS_SELECTOR, ".jp-Notebook .jp-CodeCell .cm-content")[0].click()
    for _ in driver.find_elements(By.CSS_SELECTOR, ".jp-Notebook .jp-CodeCell"):
        driver.switch_to.active_element.send_keys(Keys.SHIFT, Keys.ENTER)
    drawn = wait_for(driver, f"""return document.querySelectorAll('{STILL}').length ? 'still'
        : Array.from(document.querySelectorAll('{LIVE_PLOT}')).filter(g => g.querySelector('.main-svg')).length
          >= {outputs}""", timeout, f"{outputs} live widget(s)")
    if drawn == "still":
        raise AssertionError("JupyterLab shows the widgets' stills, not the widgets: its ipywidgets "
                             "(jupyterlab_widgets) or plotly extension is missing (pip install -r requirements.txt)")

# a plotly graph drawn by a widget view (the FigureWidget), not by a still's script
LIVE_PLOT = ".jp-OutputArea-output .widget-box .js-plotly-plot"
STILL = ".jp-OutputArea-output div[id^=rlstm-]"          # the still's div (explore/display.py), drawn instead
