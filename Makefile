# Two commands for a fresh machine: `make demo` and `make test`. Both set up .venv first.
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed-stamp
OUT ?= out/demo
SCENARIO ?= paper-fig6

# The vcan tests (tests/test_vcan.py) need vcan0: here, made here, or in the QEMU guest.
VCAN_TIMEOUT ?= 900
PYTEST_ARGS ?=
ABS_BENCH := $(VENV)/bin/abs-bench
# Only the files that hold vcan tests: collecting all of tests/ costs minutes in the guest.
VCAN_TESTS := $(shell grep -l 'pytest.mark.vcan' tests/test_*.py)
# In the guest: no .pytest_cache written over 9p; no hypothesis plugin (its import alone takes ~10 s there).
VCAN_GUEST_OPTS := -p no:cacheprovider -p no:hypothesispytest
# Where they can run: host (vcan0 is up), create (`abs-bench vcan up` can make it), guest
# (QEMU is installed), or "none: why".
VCAN_WHERE = $(PY) -c 'from tools import vcan_vm as v; up, why = v.vcan0_status(); \
	made = v.vcan0_creatable()[0]; vm, what = v.available(); \
	print("host" if up else "create" if made else "guest" if vm else f"none: {why}; no QEMU guest: {what}")'
# pytest's status 5 means no test was collected: not a failure, unless vcan tests are required.
PYTEST_RC = rc=$$?; if [ $$rc -eq 5 ]; then echo "$@: pytest collected no tests"; \
	[ "$$ABS_BENCH_REQUIRE_VCAN" = 1 ] && [ "$@" = test-vcan ] || rc=0; fi; exit $$rc

# The mypyc build (setup.py): the sources tools/native.py's MODULES names (read without
# importing the project), their packages, and the stamp that makes `make native` a no-op
# while they are unchanged.
NATIVE_SRCS := $(shell $(PYTHON) -c 'import runpy; print(*runpy.run_path("tools/native.py")["MODULES"])')
NATIVE_PKGS := $(sort $(foreach m,$(NATIVE_SRCS),$(firstword $(subst /, ,$(m)))))
NATIVE_STAMP := build/native.stamp
# Removes the in-place build; never a bare `find`, which would search . (and .venv) instead.
NATIVE_CLEAN = find $(or $(NATIVE_PKGS),$(error cannot read MODULES from tools/native.py with $(PYTHON))) \
	-name '*.so' -delete; rm -f tools/native_manifest.json
# Run again as plain Python: the modules that make native compiles. `tools.native --plain`
# puts a copy of their packages without the extension modules first on PYTHONPATH;
# --import-mode=append keeps pytest from putting the checkout, build and all, before it.
PLAIN := $(PY) -m tools.native --plain -- $(PY) -m pytest --import-mode=append
PURE_TESTS := tests/test_native.py tests/test_rawcan.py tests/test_nodes.py tests/test_supervisor.py tests/test_fuzz_nodes.py tests/test_plant.py tests/test_controller.py tests/test_codec.py tests/test_e2e.py tests/test_sliding_observer.py tests/test_ekf.py

.PHONY: demo test test-fast test-vcan venv native clean

venv: $(STAMP)

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test,native]'
	touch $(STAMP)

native: $(NATIVE_STAMP)

# The hot modules compiled with mypyc in place, beside their sources, where the editable
# install imports them (an extension module wins over the .py beside it). The old ones go
# first: a module dropped from MODULES must not keep loading its old build, and a running
# process keeps its unlinked file instead of seeing it overwritten. The venv's mypy (the
# `native` extra) compiles, not an isolated build env's (see setup.py): no second download.
$(NATIVE_STAMP): $(STAMP) setup.py tools/native.py $(NATIVE_SRCS)
	@$(NATIVE_CLEAN)
	ABS_BENCH_MYPYC=1 $(PY) setup.py --quiet build_ext --inplace
	@echo "native: $$($(PY) -m tools.native | tail -n 1)"
	@mkdir -p $(@D) && touch $@

demo: native
	$(VENV)/bin/abs-bench run --scenario $(SCENARIO) --out $(OUT)

# Everything: the host suite on the compiled build, the plain-Python sources' own tests of
# the nodes and cores, then the vcan tests wherever they can run.
test: native
	$(PY) -m pytest -m "not vcan" $(PYTEST_ARGS); $(PYTEST_RC)
	$(PLAIN) -q -m "not vcan and not slow" $(PURE_TESTS) $(PYTEST_ARGS); $(PYTEST_RC)
	@$(MAKE) --no-print-directory test-vcan

test-vcan: native
	@where=$$($(VCAN_WHERE)) || exit 1; \
	case "$$where" in \
	host) echo "test-vcan: vcan0 is up here"; \
		$(PY) -m pytest -m vcan $(VCAN_TESTS) $(PYTEST_ARGS); $(PYTEST_RC) ;; \
	create) $(ABS_BENCH) vcan up && $(PY) -m pytest -m vcan $(VCAN_TESTS) $(PYTEST_ARGS); $(PYTEST_RC) ;; \
	guest) echo "test-vcan: no vcan0 here; running the vcan tests in a QEMU guest"; \
		$(ABS_BENCH) vcan vm --timeout $(VCAN_TIMEOUT) --cwd $(CURDIR) -- \
			$(abspath $(PY)) -m pytest -m vcan $(VCAN_GUEST_OPTS) $(VCAN_TESTS) $(PYTEST_ARGS); $(PYTEST_RC) ;; \
	*) echo "test-vcan: skipped: $${where#none: }"; \
		[ "$$ABS_BENCH_REQUIRE_VCAN" != 1 ] || { echo "test-vcan: ABS_BENCH_REQUIRE_VCAN=1: failing"; exit 1; } ;; \
	esac

test-fast: native
	$(PY) -m pytest -m "not slow and not vcan"

clean:
	rm -rf out .pytest_cache build
	$(NATIVE_CLEAN)
