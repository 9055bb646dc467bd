"""Kernels forked from the warm process run a notebook as a usual kernel does, and go away after."""
import os

import nbformat
import pytest

from rlstm_utils.report import warmkernels

pytestmark = pytest.mark.skipif(not hasattr(os, "fork"), reason="needs os.fork")


def test_a_forked_kernel_runs_a_notebook_and_exits(tmp_path, monkeypatch):
    import papermill as pm

    monkeypatch.delenv("MPLBACKEND", raising=False)    # conftest's Agg: kernels would show no figure

    nb = nbformat.v4.new_notebook()
    nb.cells = [nbformat.v4.new_code_cell("import os, sys\nprint(os.getcwd(), 'torch' in sys.modules, os.getppid())"),
                nbformat.v4.new_code_cell("import matplotlib.pyplot as plt\nplt.plot([0, 1]); plt.show()")]
    src, out = tmp_path / "in.ipynb", tmp_path / "out.ipynb"
    nbformat.write(nb, src)
    with warmkernels.warm_kernels() as zygote:
        assert zygote is not None and warmkernels.WarmKernelManager.zygote is zygote
        pid = zygote.proc.pid
        pm.execute_notebook(src, out, cwd=str(tmp_path), kernel_name="python3", progress_bar=False,
                            kernel_manager_class=warmkernels.WarmKernelManager)
    assert warmkernels.WarmKernelManager.zygote is None
    cells = nbformat.read(out, as_version=4).cells
    # its cwd; torch imported before the first cell; its parent the zygote (forked, not started as usual)
    assert cells[0].outputs[0].text.split() == [str(tmp_path), "True", str(pid)]
    assert any("image/png" in o.get("data", {}) for o in cells[1].outputs)   # the inline backend


def test_turned_off_kernels_start_as_usual(monkeypatch):
    monkeypatch.setenv("RLSTM_WARM_KERNELS", "0")
    with warmkernels.warm_kernels() as zygote:
        assert zygote is None and warmkernels.WarmKernelManager.zygote is None


def test_forked_process_handle_polls_and_kills():
    pid = os.fork()
    if pid == 0:
        import time

        time.sleep(30)
        os._exit(0)
    p = warmkernels.ForkedProcess(pid)
    assert p.poll() is None
    p.kill()
    os.waitpid(pid, 0)                 # here the test is the parent and reaps it; the zygote does it itself
    assert p.wait(timeout=5) == 0


def test_only_this_interpreters_ipykernel_is_forked():
    import sys

    ok = [sys.executable, "-m", "ipykernel_launcher", "-f", "/tmp/k.json"]
    assert warmkernels._is_this_ipykernel(ok)
    assert warmkernels._is_this_ipykernel([sys.executable, "-Xfrozen_modules=off", *ok[1:]])   # ipykernel's spec
    assert not warmkernels._is_this_ipykernel([sys.executable, "-O", *ok[1:]])   # an option that changes code
    assert not warmkernels._is_this_ipykernel(["/usr/bin/false", *ok[1:]])          # another interpreter
    assert not warmkernels._is_this_ipykernel([sys.executable, "-m", "other_kernel", "-f", "/tmp/k.json"])
