# Set-up and the two README commands. `make demo` and `make test` install
# everything they need on a fresh Debian machine (as root), then run.
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
SUNDIALS_HEADER := /usr/include/idas/idas.h

.PHONY: setup bytecode demo test sundials clean

setup: $(STAMP)

sundials:
	@if [ ! -f $(SUNDIALS_HEADER) ]; then \
	  if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null; then \
	    echo "installing libsundials-dev (SUNDIALS headers for scikits-odes)"; \
	    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq libsundials-dev pkg-config; \
	  else \
	    echo "error: SUNDIALS headers ($(SUNDIALS_HEADER)) missing; install them with: sudo apt-get install libsundials-dev" >&2; \
	    exit 2; \
	  fi; \
	fi
	@# tcc compiles the generated derived parameters 100x faster than gcc (optional: cc else)
	@if ! command -v tcc >/dev/null && [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null; then \
	  echo "installing tcc (compiles the generated code that runs once per run)"; \
	  (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq tcc) \
	    || echo "warning: tcc not installed; the native backend compiles with cc alone"; \
	fi

$(STAMP): pyproject.toml | sundials
	test -x $(PY) || python3 -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	@# the packages' bytecode compiled on every core, not by pip on one (35-38 s of
	@# install became 28 s on 2 cores); a file that does not compile is left, as pip does.
	@# Not compiled: the packages' own tests and pip/setuptools, which no crashdae
	@# process imports (3,481 of 6,341 files kept; 16 s -> 8-10 s on 2 cores)
	SUNDIALS_INST=/usr $(PY) -m pip install -q --no-compile -e '.[test]'
	$(PY) -c "import compileall, re, sysconfig; paths = sysconfig.get_paths(); \
	  unused = re.compile(r'/tests?/|/site-packages/(pip|setuptools|pkg_resources)/'); \
	  [compileall.compile_dir(d, quiet=1, workers=0, rx=unused) for d in {paths['purelib'], paths['platlib']}]"
	$(PY) -c "import casadi, scikits.odes; from scikits.odes import dae; print('casadi', casadi.__version__, '| scikits.odes imports')"
	touch $(STAMP)

# crashdae's compiled modules, brought up to date (0.05 s when they are): where
# PYTHONDONTWRITEBYTECODE is set no import writes them, and every process of a
# study or of the suite would compile the package again (0.19 s an import of the cli)
bytecode: setup
	$(PY) -m compileall -q crashdae

demo: setup bytecode
	$(VENV)/bin/crashdae study paper --out out/paper

test: setup bytecode
	$(PY) -m pytest -q -n auto --dist loadfile --no-loadscope-reorder

clean:
	rm -rf $(VENV) out
