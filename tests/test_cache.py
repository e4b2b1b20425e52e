"""The on-disk cache (core/cache.py, codegen/library.py): a warm run builds and generates
nothing, a stale or damaged entry is rebuilt rather than loaded."""
import ctypes
import multiprocessing
import pickle
import time

import casadi as ca
import numpy as np
import pytest

from crashdae import cases
from crashdae.codegen import generate, library
from crashdae.core import cache, dae
from crashdae.solve import native


@pytest.fixture
def design1(models):
    return cases.load(models / "airbags" / "design1.toml")


def _residual(model, p):
    x0, z0 = model.initial_state(p)
    return np.array(model.dae_fn(0.0, x0, z0, p)[0]).ravel()


def test_a_cached_model_is_the_built_model(design1, tmp_path):
    built = design1.model()
    key = design1.structure
    first = cache.cached_model("bag", key, lambda: built, tmp_path)
    assert first is built and first.structure_digest == cache.structure_digest("bag", key)
    loaded = cache.cached_model("bag", key, lambda: pytest.fail("rebuilt a cached model"),
                                tmp_path)
    p = design1.parameters(built)
    assert loaded is not built and loaded.structure_digest == first.structure_digest
    assert loaded.state_names == built.state_names and loaded.events == built.events
    np.testing.assert_array_equal(_residual(loaded, p), _residual(built, p))


def test_a_cached_models_symbolic_part_is_deserialized_on_first_use(design1, tmp_path):
    """A warm native run needs only the model's names, defaults and scales (core/dae.py
    Model.__getattr__); asking for a Function or an expression deserializes them all."""
    built = design1.model()
    built.residual_fn                                   # a cached property, pickled too
    p = design1.parameters(built)
    native.NativeSolver(built).solve(p, 0.01)           # its library built or found
    cache.cached_model("bag", design1.structure, lambda: built, tmp_path)
    loaded = cache.cached_model("bag", design1.structure, lambda: pytest.fail("rebuilt"),
                                tmp_path)
    native.NativeSolver(loaded).solve(p, 0.01)
    assert dae._LAZY in vars(loaded)                    # the run asked for none of them
    passed_on = pickle.loads(pickle.dumps(loaded))      # still serialized: passed as it is
    assert not hasattr(loaded, "no_such_attribute") and dae._LAZY in vars(loaded)
    for model in (loaded, passed_on):
        np.testing.assert_array_equal(_residual(model, p), _residual(built, p))
        assert dae._LAZY not in vars(model) and "residual_fn" in vars(model)
        assert model.f_expr.shape == built.f_expr.shape
        assert model.unused_parameters() == built.unused_parameters()


def test_a_truncated_model_entry_is_rebuilt(design1, tmp_path):
    built = design1.model()
    cache.cached_model("bag", "k", lambda: built, tmp_path)
    (entry,) = (tmp_path / "models").iterdir()
    entry.write_bytes(entry.read_bytes()[:1000])
    again = cache.cached_model("bag", "k", lambda: built, tmp_path)
    assert again is built
    assert len(entry.read_bytes()) > 1000           # written anew


def test_the_digest_follows_the_structure_not_the_values():
    assert cache.structure_digest("bag", ("a", 1)) == cache.structure_digest("bag", ("a", 1))
    assert cache.structure_digest("bag", ("a", 1)) != cache.structure_digest("bag", ("a", 2))
    assert cache.structure_digest("bag", 1) != cache.structure_digest("eh101", 1)


def test_a_warm_library_generates_no_c_and_a_damaged_one_is_rebuilt(design1, tmp_path,
                                                                     monkeypatch, with_driver):
    with_driver(tmp_path)
    model = design1.model()
    record = tuple(model.output_names)
    cold = native.NativeLibrary(model, record, tmp_path)
    assert library.valid(cold.directory, native.LIBRARY)

    def no_generation(*args, **kwargs):
        raise AssertionError("generated C on a warm run")
    monkeypatch.setattr(native, "write_sources", no_generation)
    warm = native.NativeLibrary(model, record, tmp_path)
    assert warm.directory == cold.directory
    monkeypatch.undo()
    so = cold.directory / native.LIBRARY
    data = so.read_bytes()
    so.unlink()                                       # (this process has the old one mapped)
    so.write_bytes(data[:4096])                       # an interrupted copy
    assert not library.valid(cold.directory, native.LIBRARY)
    rebuilt = native.NativeLibrary(model, record, tmp_path)
    assert library.valid(rebuilt.directory, native.LIBRARY)


def test_a_sensitivity_library_takes_the_model_librarys_kept_functions(models, tmp_path,
                                                                        monkeypatch, with_driver):
    """The sensitivity library is built from the model library's cd_derived and
    cd_residual (solve/forward.py), and its q must be laid out as the library's.  Those
    two are kept in the library's folder when it is generated (codegen/generate.py
    ``parametric_residual``), so a later process, whose unpickled model would share its
    subexpressions otherwise and so hoist another q, derives nothing and gets the
    library's layout; a folder whose kept file is damaged has them derived again."""
    with_driver(tmp_path)
    case = cases.load(models / "eh101.toml", {"test": "1"})
    model = case.model()
    record = tuple(model.output_names)
    lib = native.NativeLibrary(model, record, tmp_path)
    n_q = ctypes.c_int.in_dll(lib.dll, "cd_nq").value
    with ca.global_pickle_context():
        blob = pickle.dumps(model)
    with ca.global_unpickle_context():
        later = pickle.loads(blob)                     # as another process loads it

    def no_derivation(*args, **kwargs):
        raise AssertionError("derived the model library's Functions again")
    monkeypatch.setattr(generate, "model_functions", no_derivation)
    derived, residual = generate.parametric_residual(later, record, lib.directory)
    assert derived.nnz_out(0) == n_q == residual.nnz_in(4)
    kept = lib.directory / generate.KEPT_FUNCTIONS
    kept.write_bytes(kept.read_bytes()[:1000])        # truncated: derived anew, not loaded
    with pytest.raises(AssertionError, match="derived the model library's Functions again"):
        generate.parametric_residual(later, record, lib.directory)


def test_a_model_without_digest_is_found_by_its_generated_sources(design1, tmp_path):
    """Models built outside a case (tests, scripts) have no structure digest."""
    calls = []

    def write(src):
        calls.append(src)
        (src / "lib.c").write_text("int f(void) { return 1; }")
        return b"the sources"
    build = lambda src: (src / "lib.so").write_bytes(b"a library")
    one = library.cached_library("t", "lib.so", write, build, None, tmp_path)
    two = library.cached_library("t", "lib.so", write, lambda src: pytest.fail("rebuilt"),
                                 None, tmp_path)
    assert one == two and len(calls) == 2 and not (tmp_path / "index").exists()


def test_machines_with_other_build_flags_keep_a_library_each(tmp_path, monkeypatch):
    """The optimised build's flags (codegen/library.py host_flags: AVX2 where the processor
    has it) name the folder and the index entry: a cache shared with a machine of another
    kind never hands it a library built for this one, and each finds its own again."""
    built = []

    def write(src):
        return b"the same sources"

    def build(src):
        built.append(library.host_flags())
        (src / "lib.so").write_bytes(" ".join(library.host_flags()).encode())
    folders = {}
    for flags in [("-O2", "-mavx2", "-ffp-contract=off"), ("-O1",)] * 2:
        monkeypatch.setattr(library, "host_flags", lambda flags=flags: flags)
        folder = library.cached_library("t", "lib.so", write, build, "key", tmp_path)
        assert (folder / "lib.so").read_text() == " ".join(flags)
        folders.setdefault(flags, set()).add(folder)
    assert len(built) == 2 and all(len(f) == 1 for f in folders.values())
    assert len(set.union(*folders.values())) == 2 and len(list((tmp_path / "index").iterdir())) == 2


def test_host_flags_are_the_portable_ones_without_avx2(monkeypatch):
    library.host_flags.cache_clear()
    monkeypatch.setattr(library.platform, "machine", lambda: "aarch64")
    try:
        assert library.host_flags() == ("-O1",)
    finally:
        library.host_flags.cache_clear()


def test_the_driver_object_is_compiled_once_and_follows_its_sources(tmp_path):
    """codegen/library.py reuse_object: kept after a build, copied into the next one
    (newer than its sources, so make leaves it), and a changed source names another."""
    src = tmp_path / "src"
    src.mkdir()
    (src / "driver.c").write_text("int driver(void) { return 1; }\n")
    kept = library.reuse_object(src, "driver.o", ("driver.c",), tmp_path)
    assert not kept.reused and not (src / "driver.o").exists()      # nothing kept yet
    (src / "driver.o").write_bytes(b"compiled once")
    kept.keep()
    (entry,) = (tmp_path / "objects").iterdir()
    assert entry.read_bytes() == b"compiled once"
    again = tmp_path / "again"
    again.mkdir()
    (again / "driver.c").write_text("int driver(void) { return 1; }\n")
    library.reuse_object(again, "driver.o", ("driver.c",), tmp_path)
    assert (again / "driver.o").read_bytes() == b"compiled once"
    assert (again / "driver.o").stat().st_mtime_ns >= (again / "driver.c").stat().st_mtime_ns
    other = tmp_path / "other"
    other.mkdir()
    (other / "driver.c").write_text("int driver(void) { return 2; }\n")
    library.reuse_object(other, "driver.o", ("driver.c",), tmp_path)
    assert not (other / "driver.o").exists()


def test_a_second_structure_links_the_kept_driver(models, tmp_path):
    """The first native build keeps the driver's object; the next structure's build
    links it (no driver.o compiled) and loads: its dimensions are read through the driver."""
    bag = cases.load(models / "airbags" / "design1.toml")
    first = bag.model()
    native.NativeLibrary(first, tuple(first.output_names), tmp_path)
    (entry,) = (tmp_path / "objects").glob("driver-*.o")
    inner = cases.load(models / "airbags" / "design1_anti_bottoming.toml").model()
    lib = native.NativeLibrary(inner, tuple(inner.output_names), tmp_path)
    assert (lib.directory / "driver.o").read_bytes() == entry.read_bytes()
    assert (lib.directory / "driver.o").stat().st_mtime_ns < (
        lib.directory / "model_part0.o").stat().st_mtime_ns   # not compiled by this make


def test_processes_needing_one_library_compile_it_once(tmp_path):
    """Two processes asking for the same library at once: one builds, the other waits
    for it (codegen/library.py one_builder) and loads the same folder."""
    builds = tmp_path / "builds.txt"

    def write(src):
        (src / "lib.c").write_text("int f(void) { return 1; }")
        return b"the same sources"

    def build(src):
        with open(builds, "a") as fh:
            fh.write("built\n")
        time.sleep(1.0)                              # long enough for the other to arrive
        (src / "lib.so").write_bytes(b"a library")

    def ask(queue):
        queue.put(str(library.cached_library("t", "lib.so", write, build, None, tmp_path)))
    ctx = multiprocessing.get_context("fork")
    queue = ctx.Queue()
    workers = [ctx.Process(target=ask, args=(queue,)) for _ in range(2)]
    for w in workers:
        w.start()
    folders = {queue.get(timeout=30) for _ in workers}
    for w in workers:
        w.join(timeout=30)
    assert builds.read_text() == "built\n" and len(folders) == 1


def test_a_damaged_kept_driver_is_compiled_anew(models, tmp_path, with_driver):
    """A kept driver object that does not link (a truncated copy) costs one failed make:
    it is dropped and the build compiles the driver itself."""
    with_driver(tmp_path)
    bag = cases.load(models / "airbags" / "design1.toml").model()
    native.NativeLibrary(bag, tuple(bag.output_names), tmp_path)
    (entry,) = (tmp_path / "objects").glob("driver-*.o")
    entry.write_bytes(entry.read_bytes()[:200])
    inner = cases.load(models / "airbags" / "design1_anti_bottoming.toml").model()
    lib = native.NativeLibrary(inner, tuple(inner.output_names), tmp_path)
    assert library.valid(lib.directory, native.LIBRARY)
    assert len(entry.read_bytes()) > 200              # kept anew, whole
