# Two commands do everything on a fresh machine with Python 3.11: `make demo` and `make test`.
PYTHON ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test bench lint install kernels clean figures

$(STAMP): pyproject.toml
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test,bench]'
	@touch $(STAMP)

install: $(STAMP)

# Compile (or load from numba's cache) every kernel once, in one process, before anything runs them
# in parallel: the simulator's rate loop, the solver, and the IK of the four paper missions.
kernels: $(STAMP)
	$(BIN)/python -c "import vehicle_sim.control_kernels as v; v.warm_up(); \
	from companion.control.ik import MissionIk; from companion.missions import load_mission; \
	[MissionIk(load_mission(f'missions/{m}.yaml')) for m in ('aerial_case1', 'aerial_case2', 'movo_case1', 'movo_case2')]"

demo: kernels
	$(BIN)/companion sim missions/aerial_case1.yaml --log flight-logs/demo.mcap
	$(BIN)/companion log info flight-logs/demo.mcap
	$(BIN)/companion log plot flight-logs/demo.mcap --out flight-logs/demo-figures

# The paper's Figs. 3, 4, 7 and 10 from the four experiments, flown in lockstep with seed 0 (as
# tests/paper flies them), so the same tree gives the same PNG bytes: docs/figures/fig{3,4,7,10}.png.
FIGURE_MISSIONS := aerial_case1 aerial_case2 movo_case1 movo_case2

figures: kernels
	@mkdir -p flight-logs/figures
	for m in $(FIGURE_MISSIONS); do \
	  $(BIN)/companion sim missions/$$m.yaml --seed 0 --speed max --no-live --log flight-logs/figures/$$m.mcap || exit 1; \
	done
	$(BIN)/python -c "from companion.flightlog import read_log; from companion.flightlog.plot import paper_figures; \
	missions = {3: 'aerial_case1', 4: 'aerial_case2', 7: 'movo_case1', 10: 'movo_case2'}; \
	print(*paper_figures({n: read_log(f'flight-logs/figures/{m}.mcap') for n, m in missions.items()}, 'docs/figures'))"

# The type check runs beside the kernels' compilation (one core each), then the suite on both.
test: $(STAMP)
	$(BIN)/ruff check aerial_interfaces companion vehicle_sim arms tests benchmarks
	$(BIN)/python -m mypy companion/tpik & mypy=$$!; $(MAKE) --no-print-directory kernels; \
	kernels=$$?; wait $$mypy && test $$kernels -eq 0
	$(BIN)/python -m pytest -n 2 --dist loadgroup

bench: $(STAMP)
	$(BIN)/python benchmarks/ik_step.py
	$(BIN)/python benchmarks/sim_speed.py
	$(BIN)/python benchmarks/arm_latency.py
	$(BIN)/python benchmarks/mocap_to_setpoint.py
	$(BIN)/python benchmarks/sim_cpu.py
	$(BIN)/python benchmarks/arms_cpu.py
	$(BIN)/python benchmarks/zenoh_messages.py
	$(BIN)/python benchmarks/stack_speed.py --speed max --runs 1

lint: $(STAMP)
	$(BIN)/ruff check aerial_interfaces companion vehicle_sim arms tests benchmarks

clean:
	rm -rf $(VENV) build *.egg-info
