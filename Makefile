# railmr: the two commands a newcomer types are `make run` and `make test`.
PY      ?= python3.11
VENV    := .venv
VPY     := $(VENV)/bin/python
STAMP   := $(VENV)/.railmr-installed
PKGS    := railmr_msgs_py railmr_plant railmr_damper railmr_controller railmr_bringup
export ROS_AUTOMATIC_DISCOVERY_RANGE ?= LOCALHOST
export AMENT_PREFIX_PATH ?= $(CURDIR)/$(VENV)
export MPLBACKEND ?= Agg

.PHONY: venv run test bench clean

venv: $(STAMP)

$(STAMP): requirements.txt $(foreach p,$(PKGS),railmr_ws/src/$(p)/setup.py)
	test -x $(VPY) || $(PY) -m venv $(VENV)
	$(VPY) -m pip install --quiet --upgrade pip
	$(VPY) -m pip install --quiet -r requirements.txt
	$(VPY) -m pip install --quiet --no-deps $(foreach p,$(PKGS),-e railmr_ws/src/$(p))
	touch $(STAMP)

# Main job: passive vs semi-active study with a report (see README).
run: venv
	$(VENV)/bin/railmr study --out out/study

test: venv
	bash scripts/run_tests.sh

bench: venv
	$(VPY) bench/run_benchmarks.py --out BENCHMARKS.md

clean:
	rm -rf out build install log
