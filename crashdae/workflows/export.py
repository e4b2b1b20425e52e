"""`crashdae export`: a crash or bag case as a standalone C program in a folder.

>>> export_case("models/eh101.toml", "out/t1", {"test": "1", "airbags": "design1"})
>>> # then: make -C out/t1 && out/t1/simulate --out out/t1

Everything is checked before the folder is touched: the case (as for
``crashdae crash`` / ``crashdae bag``), the folder (new, empty, or an earlier
export whose files are as it wrote them: ``export.sha256`` holds their digests),
and what building needs (a C compiler, make, the SUNDIALS and KLU headers).
``force`` overwrites an edited or foreign folder's files of these names.  A
failure removes what this call wrote.
"""
from __future__ import annotations

import hashlib
import shutil
from pathlib import Path

from crashdae import cases
from crashdae.core import relations as validity
from crashdae.core.files import atomic_write_text
from crashdae.core.schema import ConfigError
from crashdae.codegen.generate import DRIVER_FILES, PART_FILES, write_sources
from crashdae.codegen.library import make_with_kept_objects

#: what an export folder holds; anything else in DIR makes the request bad
EXPORT_FILES = set(DRIVER_FILES) | set(PART_FILES) | {
    "model.c", "model_derived.c", "model_info.c", "model_run.c", "model_checks.c",
    "model_margins.c", "parameters.txt", "README.md"}
#: the digests of an export's files, as ``sha256sum`` writes them (``sha256sum -c`` checks)
MANIFEST = "export.sha256"
BUILD_FILES = {"simulate", "libcrashdae_model.so", "history.csv", "summary.json"}
HEADERS = {"SUNDIALS IDAS": "/usr/include/idas/idas.h",
           "SUNDIALS KLU linear solver": "/usr/include/sunlinsol/sunlinsol_klu.h",
           "SuiteSparse KLU": "/usr/include/suitesparse/klu.h"}


def check_build_tools() -> None:
    for tool, package in (("cc", "gcc"), ("make", "make")):
        if shutil.which(tool) is None:
            raise ConfigError("export", "", f"no {tool} found (apt-get install {package}); "
                              "the exported program is built with it")
    for what, header in HEADERS.items():
        if not Path(header).is_file():
            raise ConfigError("export", "", f"{what} headers missing ({header}); "
                              "apt-get install libsundials-dev")


def check_folder(out: Path, force: bool = False) -> None:
    """``out`` is new, empty, or an earlier export unchanged since (its manifest); with
    ``force`` any folder."""
    if out.exists() and not out.is_dir():
        raise ConfigError("--out", str(out), "exists and is not a folder")
    if not out.is_dir() or force:
        return
    other = sorted(p.name for p in out.iterdir()
                   if p.name not in EXPORT_FILES | BUILD_FILES | {MANIFEST} and p.suffix != ".o")
    if other:
        raise ConfigError("--out", str(out), f"exists and holds other files "
                          f"({', '.join(other[:3])}{', ...' if len(other) > 3 else ''}); "
                          "choose a new or empty folder, or --force")
    ours = sorted(p.name for p in out.iterdir() if p.name in EXPORT_FILES)
    if ours and not (out / MANIFEST).is_file():
        raise ConfigError("--out", str(out), f"holds {ours[0]} but was not written by crashdae "
                          f"export (no {MANIFEST}); choose a new folder, or --force")
    edited = [name for name, digest in _manifest(out).items()
              if (out / name).is_file() and _sha256(out / name) != digest]
    if edited:
        raise ConfigError("--out", str(out), f"{edited[0]} was edited since it was exported "
                          f"({MANIFEST}); keep it elsewhere, or --force to overwrite it")


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _manifest(out: Path) -> dict[str, str]:
    """file name -> sha256 of an earlier export (empty if none)."""
    path = out / MANIFEST
    if not path.is_file():
        return {}
    pairs = (line.split(maxsplit=1) for line in path.read_text().splitlines() if line.strip())
    return {name.strip(): digest for digest, name in pairs}


def write_manifest(out: Path) -> None:
    names = sorted(p.name for p in out.iterdir() if p.name in EXPORT_FILES)
    atomic_write_text(out / MANIFEST, "".join(f"{_sha256(out / n)}  {n}\n" for n in names))


def export_case(source, out_dir, options: dict | None = None, overrides=None,
                build: bool = False, force: bool = False) -> Path:
    """Write ``out_dir`` (see the module doc) for the case ``source`` with ``options``
    (cases/base.py); with ``build`` also run make in it."""
    overrides = list(overrides or [])
    case = cases.load(source, options, overrides)
    model = case.model()
    plan, p = case.plan(model), case.parameters(model)
    origin = case.command("export") + "".join(f" --set {o}" for o in overrides)
    out = Path(out_dir)
    check_folder(out, force)
    check_build_tools()
    created = not out.exists()
    try:
        checks = validity.export_checks(model, case.schema(), case.values(), case.relations())
        write_sources(model, plan.recorded(model), out, plan, p, origin, checks)
        write_manifest(out)
        if build:
            _make(out)
    except BaseException:
        if created:
            shutil.rmtree(out, ignore_errors=True)
        raise
    return out


def _make(out: Path) -> None:
    """The program, linking the objects an earlier export of the same structure compiled
    (codegen/library.py ``make_with_kept_objects``)."""
    done = make_with_kept_objects(out, "all", generated=True)
    if done.returncode:
        raise ConfigError("export", str(out), "make failed: "
                          + " ".join(done.stderr.strip().splitlines()[-2:]))
