# Two commands: `make report` (the main job) and `make test`. Both create .venv when missing.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
PROFILE ?= paper

.PHONY: report report-history test test-suite test-no-native test-heavy test-heavy-suite benchmark nodes lab clean

$(STAMP): requirements.txt pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -r requirements.txt
	$(BIN)/python -m pip install --quiet --no-deps -e .
	$(BIN)/python -m ipykernel install --sys-prefix --name python3 > /dev/null
	touch $(STAMP)

report: $(STAMP)  ## regenerate reports/ (PROFILE=paper|quick)
	$(BIN)/python -m rlstm_utils report --profile $(PROFILE)

report-history: $(STAMP)  ## the variant with per-trajectory (history) normalisation, in reports/history/
	$(BIN)/python -m rlstm_utils report --profile $(PROFILE) --normalisation history \
		--out reports/history --data-root data/history
	$(BIN)/python -m rlstm_utils index --out reports

test: $(STAMP)  ## lint, unit tests + every notebook headless (quick profile)
	$(BIN)/ruff check .
	$(MAKE) --no-print-directory test-suite

# a module's tests, and those that read the quick report, stay on one worker; tests/conftest.py orders the
# groups longest first, and --no-loadscope-reorder keeps that order (xdist's own puts the largest counts first)
test-suite: $(STAMP)  ## unit tests + every notebook headless (quick profile), on two workers
	$(BIN)/python -m pytest -n 2 --dist loadgroup --no-loadscope-reorder -m "not heavy"

# what make test leaves out to stay within five minutes (pyproject.toml's `heavy` marker, and training without a
# compiler beside it); CI runs it after make test; each one's output is printed when it ends
test-heavy: $(STAMP)  ## faults injected into real processes, deployments started twice, the worked solutions, no cc
	$(MAKE) --no-print-directory -j2 --output-sync=target test-heavy-suite test-no-native

test-heavy-suite: $(STAMP)
	$(BIN)/python -m pytest -n 2 --dist loadgroup --no-loadscope-reorder -m heavy

# one torch thread: these models are tiny, and on a busy 2-core machine torch's spinning OpenMP threads
# make this subset take minutes instead of ~25 s. Left out here (run natively in the suite): the early-stopping
# options and pretraining's loss curve, 66 s on the PyTorch path, whose steps the backends-agree tests compare
test-no-native: $(STAMP)  ## training and the online loop as on a machine without `cc` (PyTorch fast path)
	RLSTM_NATIVE=0 OMP_NUM_THREADS=1 $(BIN)/python -m pytest -q -p no:cacheprovider -m "not slow" \
		--deselect tests/test_online.py::test_fewer_iterations_options \
		--deselect tests/test_training.py::test_pretraining_lowers_the_loss_and_is_reproducible \
		tests/test_online.py tests/test_training.py tests/test_guards.py tests/test_fast.py

benchmark: $(STAMP)  ## online throughput: naive loop vs lockstep trainer
	$(BIN)/python benchmarks/online_throughput.py

# the encounter scenario replayed through a local nats-server, the router and NODES nodes (1, 2 or 4), then
# checked against one follow --tick-grid on the same replay (docs/scale.md); needs nats-server
NODES ?= 4
NODES_DIR := data/processed/nodes
nodes: $(STAMP)  ## the multi-node deployment on one machine: broker, router, NODES nodes, alerts (NODES=1|2|4)
	$(BIN)/python -m rlstm_utils simulate --scenario encounters --seed 3 --out $(NODES_DIR)/encounters.csv \
		--sbs $(NODES_DIR)/encounters.sbs
	rm -f $(NODES_DIR)/alerts.jsonl
	$(BIN)/python -m rlstm_utils nodes local --replay $(NODES_DIR)/encounters.sbs --alerts $(NODES_DIR)/alerts.jsonl \
		--nodes $(NODES) --origin=36.0,120.0 --status $(NODES_DIR)/status --check

lab: $(STAMP)  ## open the notebooks in JupyterLab
	$(BIN)/jupyter lab notebooks/

clean:  ## remove derived data (data/raw and reports/ are kept)
	rm -rf data/processed
