# Set-up and the two README commands. `make demo` and `make test` install
# everything they need on a fresh Debian machine (as root), then run.
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
SUNDIALS_HEADER := /usr/include/idas/idas.h

.PHONY: setup bytecode demo test sundials clean

setup: $(STAMP)

# One apt transaction for what is missing: libsundials-dev (needed) and tcc
# (optional: it compiles the generated code that runs once per run 100x faster
# than gcc; without it cc does all).  Recommended packages are not installed:
# none of them is used (156 packages on a fresh machine become 147); the C
# library's headers, which gcc and tcc only recommend, are asked for by name.
APT_INSTALL := DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends

sundials:
	@need=; want=; \
	[ -f $(SUNDIALS_HEADER) ] || need="libsundials-dev pkg-config libc6-dev"; \
	command -v tcc >/dev/null || want=tcc; \
	if [ -z "$$need$$want" ]; then exit 0; fi; \
	if [ "$$(id -u)" != 0 ] || ! command -v apt-get >/dev/null; then \
	  [ -z "$$need" ] && exit 0; \
	  echo "error: SUNDIALS headers ($(SUNDIALS_HEADER)) missing; install them with: sudo apt-get install libsundials-dev" >&2; \
	  exit 2; \
	fi; \
	echo "installing with apt-get:" $$need $$want; \
	if ! { apt-get update -qq && $(APT_INSTALL) $$need $$want; }; then \
	  if [ -n "$$need" ]; then $(APT_INSTALL) $$need || exit 2; fi; \
	  [ -z "$$want" ] || echo "warning: tcc not installed; the native backend compiles with cc alone"; \
	fi

$(STAMP): pyproject.toml | sundials
	test -x $(PY) || python3 -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	@# scikits-odes-sundials, the one package pip builds from source here (5 Cython
	@# modules, 67 s on one core), builds its modules side by side (setuptools'
	@# build_ext --parallel, set by DIST_EXTRA_CONFIG) and without debug information
	@# (Python's own CFLAGS but -g: the same machine code, its .text compared byte
	@# for byte): 33 s on 2 cores.  A CFLAGS of the caller's own (not empty) is kept.
	@# The packages' bytecode is compiled on every core, not by pip on one (35-38 s of
	@# install became 28 s on 2 cores); a file that does not compile is left, as pip does.
	@# Not compiled: the packages' own tests and pip/setuptools, which no crashdae
	@# process imports (3,481 of 6,341 files kept; 16 s -> 8-10 s on 2 cores)
	printf '[build_ext]\nparallel = %s\n' "$$(nproc)" > $(VENV)/build_ext.cfg
	flags="$$($(PY) -c 'import sysconfig; print(*[f for f in sysconfig.get_config_var("CFLAGS").split() if f != "-g"], "-g0")')"; \
	  SUNDIALS_INST=/usr DIST_EXTRA_CONFIG=$(abspath $(VENV))/build_ext.cfg CFLAGS="$${CFLAGS:-$$flags}" \
	  $(PY) -m pip install -q --no-compile -e '.[test]'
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
