import os
import sys

# One thread for the OpenMP / BLAS pools of torch and numpy, in the test processes and in every process they
# start (notebook kernels, command lines): the networks are tiny, and with `make test`'s two workers on two
# cores a second thread per process only spins on the core the other worker needs (a run of the training
# tests took 4-5x the CPU time without this). Set before numpy and torch are imported; the native kernels
# take their thread count as an argument (RLSTM_THREADS), so their multi-threaded path is tested as before.
# Their idle threads sleep (PASSIVE): the kernels run on torch's libgomp, which reads OMP_WAIT_POLICY when
# torch is imported, before learning.native sets it (test_budget alone on a busy machine: 19 -> 11 s of CPU).
for _name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_name, "1")
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
# nbformat's jsonschema builds rfc3987_syntax's grammar (~2.5 s per process) for "iri" formats that the
# notebook schemas never use; the report's own processes skip it the same way (report.build._quiet_imports)
sys.modules.setdefault("rfc3987_syntax", None)

import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
import pytest  # noqa: E402

os.environ.setdefault("MPLBACKEND", "Agg")


def make_traj(n=30, traj_id="a", flight_id=None, dt=2.0, lat0=36.0, lon0=120.0, v_north=10.0, alt=100.0):
    """A straight, steady trajectory in the tidy schema (v_north m/s)."""
    t = np.arange(n) * dt
    return pd.DataFrame(dict(traj_id=traj_id, flight_id=flight_id or traj_id, t=t,
                             lat=lat0 + v_north * t / 111_000.0, lon=lon0, alt=alt))


@pytest.fixture
def traj():
    return make_traj


@pytest.fixture(scope="session")
def _uav_sim_corpus():
    from rlstm_utils.data import simulate

    return simulate.simulate()


@pytest.fixture
def uav_sim_corpus(_uav_sim_corpus):
    """``simulate.simulate()`` with its defaults: uav-sim's corpus (74 missions, seed 0), ~7 s to draw, drawn
    once per worker; each test gets a copy of its own."""
    return _uav_sim_corpus.copy()


@pytest.fixture(scope="session")
def quick_report(tmp_path_factory):
    """The whole report, quick profile, both datasets, into a temporary folder."""
    from rlstm_utils.report import build

    root = tmp_path_factory.mktemp("report")
    out, data = root / "reports", root / "data"
    index = build.run(profile="quick", out=out, data_root=data, jobs=2)
    return dict(index=index, out=out, data=data)


# The order the groups are handed out in (`make test` keeps it with --no-loadscope-reorder), from
# `--durations=0` on a 2-core AMD EPYC: the quick report's group first (its build, ~100 s, uses both cores);
# beside it, on the other worker, the groups that mostly wait (on a Dask cluster, nats-server, processes
# they start), so the build's second process has a core; then the longest, so that the two workers end
# together. Every other group comes after them, in collection order.
LONGEST_FIRST = (
    "quick_report",                                          # ~125 s building the report, then its readers
    "tests/test_scale.py", "tests/test_fuzz_nodes.py", "tests/test_deployment_security.py",     # mostly waiting
    "tests/test_screen.py", "tests/test_beast.py",
    "tests/test_solutions.py", "tests/test_broker.py", "tests/test_live_service.py", "tests/test_nodes.py",
    "tests/test_fuzz_cli.py", "tests/test_cli.py", "tests/test_lab_browser.py",
    "traffic_samples",                # test_sources, test_heldout, test_cleaning, heldout's doctests: ~28 s
    "tests/test_evidence.py", "tests/test_probability.py", "tests/test_surveillance.py", "tests/test_report.py",
    "tests/test_sweep.py", "tests/test_fuzz_follow.py", "tests/test_generator.py", "tests/test_warmkernels.py",
    "tests/test_split_normalise.py",
)


# modules whose tests read traffic's bundled samples: importing traffic.data.samples takes ~6 s of CPU in each
# process, so they share a group (one worker) and pay it once
TRAFFIC_SAMPLES = ("tests/test_sources.py", "tests/test_heldout.py", "tests/test_cleaning.py",
                   "rlstm_utils/data/heldout.py")


def _group(item) -> str:
    if "quick_report" in getattr(item, "fixturenames", ()):
        return "quick_report"
    module = item.nodeid.split("::")[0]
    return "traffic_samples" if module in TRAFFIC_SAMPLES else module


def pytest_collection_modifyitems(config, items):
    """For pytest-xdist's ``--dist loadgroup`` (``make test`` runs ``-n 2``): a module's tests go to one worker,
    so its module fixtures are made once, and every test that reads the quick report goes to one worker, so
    the report (a session fixture, made once per worker) is made once; the modules of :data:`TRAFFIC_SAMPLES`
    share one group. On a worker, the groups are put in the order of :data:`LONGEST_FIRST` (each group's
    tests in their own order)."""
    groups = {}
    for item in items:
        groups[item] = _group(item)
        item.add_marker(pytest.mark.xdist_group(groups[item]))
    if os.environ.get("PYTEST_XDIST_WORKER"):
        rank = {g: k for k, g in enumerate(LONGEST_FIRST)}
        items.sort(key=lambda item: rank.get(groups[item], len(rank)))      # stable: the rest as collected


# the broker tests' fixtures: a nats-server on a free loopback port with a temporary store
def _missing() -> str | None:
    if _broker().server_path() is None:
        return "nats-server is not installed (Debian package nats-server)"
    try:
        import nats  # noqa: F401
    except ImportError:
        return "nats-py is not installed (pip install -r requirements.txt: nats-py)"
    return None


@pytest.fixture
def tools():
    missing = _missing()
    if missing:
        if os.environ.get("RLSTM_REQUIRE_ALL") == "1":
            pytest.fail(f"the broker tests are required (RLSTM_REQUIRE_ALL=1): {missing}")
        pytest.skip(missing)


@pytest.fixture
def url(tools, tmp_path):
    with _broker().local_server(tmp_path / "store") as address:
        yield address


def _broker():
    from rlstm_utils.nodes import broker

    return broker
