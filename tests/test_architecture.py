"""The import directions of docs/ARCHITECTURE.md, checked on the source.

An AST walk over ``rbcvision/`` collects every import, at module level or inside
a function (an import deferred for speed is a dependency all the same), and
resolves it to the package's own modules. The rules speak of *areas*: the first
name under ``rbcvision`` (``rbcvision.segment`` and ``rbcvision.segment.split``
are both the area ``segment``), so they keep holding when a module becomes a
package. A new top-level module must be given a layer below (the first test
says so).
"""

from __future__ import annotations

import ast
from dataclasses import dataclass, field
from pathlib import Path

import pytest

import rbcvision

PACKAGE = Path(rbcvision.__file__).parent

# --- the layers (docs/ARCHITECTURE.md, "Which way imports run") ---------------------
#: Generic helpers every layer may use; they import only each other.
BASE = {"errors", "files", "params", "calibration", "geometry", "shapes", "contracts",
        "manifest", "selection"}
#: Frame reading and the part of the frame to read: know nothing of cells.
READING = {"reading", "view"}
#: The image-processing stages.
STAGES = {"channel", "background", "segment", "edges", "measure", "link", "flow", "clusters",
          "quality", "fragments", "motion", "link_chamber"}
#: Composing the stages into a run, and what is written beside its tables.
COMPOSE = {"pipeline", "config", "outputs", "overlay"}
#: Reading the output tables: statistics, figures, scoring against truth.
ANALYSIS = {"stats", "figures", "validate"}
#: Thin layers over the Python API.
ENTRY = {"cli", "commands", "batch", "__main__", "_compile"}
#: The vesicle simulator: numerics only.
SIM = {"sim"}
#: Synthetic frames with known truth, drawn from the simulator's outlines.
RENDER = {"render", "synth"}
LAYERS = (BASE, READING, STAGES, COMPOSE, ANALYSIS, ENTRY, SIM, RENDER)

#: Stage internals that statistics, figures and the renderer never reach into.
INTERNALS = {"segment", "edges", "link", "flow", "background", "channel", "motion",
             "link_chamber"}
#: What the simulator may import: generic helpers only (no tables of cells, no images).
SIM_MAY_IMPORT = {"errors", "files", "params", "geometry"}
#: The only module that imports dask (dask.distributed included).
DASK_MODULE = "rbcvision.batch.tasks"
DASK = {"dask", "distributed"}


# --- the walk -------------------------------------------------------------------------
def module_files(package: Path = PACKAGE) -> dict[str, Path]:
    """Dotted name -> file of every module of the package under ``package``."""
    out = {}
    for path in sorted(package.rglob("*.py")):
        parts = list(path.relative_to(package.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts.pop()
        out[".".join(parts)] = path
    return out


@dataclass(frozen=True)
class Import:
    source: str
    """Importing module (dotted name)."""
    target: str
    """Imported module: one of the package's own, or the top-level name of another package."""
    line: int

    def __str__(self):
        return f"{self.source}:{self.line} imports {self.target}"


def imports(package: Path = PACKAGE) -> list[Import]:
    """Every import in the package, resolved to the modules it loads."""
    files = module_files(package)
    root = package.name
    out = []
    for name, path in files.items():
        here = name if path.name == "__init__.py" else name.rpartition(".")[0]
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            for target in _targets(node, here):
                if target.split(".")[0] != root:
                    out.append(Import(name, target.split(".")[0], node.lineno))
                    continue
                # `from . import a` loads module `a`; `from .a import f` loads `a` only
                while target and target not in files:
                    target = target.rpartition(".")[0]
                out.append(Import(name, target, node.lineno))
    return out


def _targets(node, here: str) -> list[str]:
    if isinstance(node, ast.Import):
        return [a.name for a in node.names]
    if not isinstance(node, ast.ImportFrom):
        return []
    if node.level:
        parts = here.split(".")
        base = ".".join(parts[:len(parts) - node.level + 1])
        module = f"{base}.{node.module}" if node.module else base
    else:
        module = node.module
    return [module] + [f"{module}.{a.name}" for a in node.names]


def area(module: str) -> str:
    """``rbcvision.segment.split`` -> ``segment``; the package itself -> ``""``."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else ""


GRAPH = imports()
OWN = [i for i in GRAPH if i.target.split(".")[0] == PACKAGE.name]
AREAS = {area(m) for m in module_files()} - {""}


def _between(sources: set[str]) -> list[Import]:
    """Imports from the areas ``sources`` into other areas (the package facade aside:
    ``rbcvision/__init__`` imports lazily, for ``__version__`` and the public names)."""
    return [i for i in OWN if area(i.source) in sources and area(i.target) not in ("", area(
        i.source))]


# --- the rules ------------------------------------------------------------------------
@dataclass(frozen=True)
class Rule:
    text: str
    sources: set
    allowed: set | None = None
    """Areas the sources may import (None: any but ``forbidden``)."""
    forbidden: set = field(default_factory=set)

    def violations(self) -> list[str]:
        return sorted({str(i) for i in _between(self.sources)
                       if (self.allowed is not None and area(i.target) not in self.allowed)
                       or area(i.target) in self.forbidden})


ABOVE_STAGES = COMPOSE | ANALYSIS | ENTRY | SIM | RENDER
RULES = {
    "base": Rule("the base layer imports only the base layer", BASE, allowed=BASE),
    "reading": Rule("reading knows nothing of cells (no stage, no table of cells)", READING,
                    allowed=BASE - {"shapes", "contracts", "geometry", "manifest"}),
    "stages": Rule("stages never import the pipeline, the CLI, batch, statistics or the "
                   "renderer", STAGES, forbidden=ABOVE_STAGES),
    "compose": Rule("composing never imports the entry layers", COMPOSE, forbidden=ENTRY),
    "sim-pipeline": Rule("the simulator imports no reading, stage, run, table reader, entry "
                         "point or renderer", SIM, forbidden=READING | STAGES | ANALYSIS | ENTRY
                         | RENDER | {"pipeline", "overlay"}),
    "sim-generic": Rule("the simulator imports nothing of the image pipeline: generic helpers "
                        "only", SIM, allowed=SIM_MAY_IMPORT),
    "render": Rule("the renderer knows nothing of segmentation, the pipeline or the CLI",
                   RENDER, forbidden=INTERNALS | {"pipeline"} | ANALYSIS | ENTRY),
    "render-config": Rule("the renderer does not read the pipeline's configuration", RENDER,
                          forbidden={"config"}),
    "analysis": Rule("statistics and figures read tables, never a stage's internals", ANALYSIS,
                     forbidden=INTERNALS | {"pipeline"} | ENTRY),
}
#: Rules broken today by modules that other work is moving; strict: once they hold,
#: the mark must go.
#: rules known to be broken, with the reason (strict xfails: they fail once mended)
KNOWN: dict[str, str] = {}


def test_every_area_has_a_layer():
    assert not AREAS - set().union(*LAYERS), "give the new module a layer in this test"
    assert len(set().union(*LAYERS)) == sum(map(len, LAYERS)), "an area in two layers"


@pytest.mark.parametrize("key", [
    pytest.param(k, marks=pytest.mark.xfail(reason=KNOWN[k], strict=True)) if k in KNOWN
    else k for k in RULES])
def test_import_direction(key):
    rule = RULES[key]
    assert rule.violations() == [], rule.text


def test_only_the_batch_tasks_import_dask():
    found = [str(i) for i in GRAPH if i.target in DASK and i.source != DASK_MODULE]
    assert found == []
    assert any(i.source == DASK_MODULE and i.target in DASK for i in GRAPH)


def test_no_cycle_between_areas():
    edges: dict[str, set[str]] = {}
    for i in _between(AREAS):
        edges.setdefault(area(i.source), set()).add(area(i.target))
    cycles = []

    def visit(node, path):
        for nxt in sorted(edges.get(node, ())):
            if nxt in path:
                cycles.append(" -> ".join([*path[path.index(nxt):], nxt]))
            elif nxt not in done:
                visit(nxt, [*path, nxt])
        done.add(node)

    done: set[str] = set()
    for start in sorted(edges):
        if start not in done:
            visit(start, [start])
    assert cycles == []


def test_the_walk_resolves_relative_and_deferred_imports(tmp_path):
    pkg = tmp_path / "rbcvision"
    (pkg / "seg").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "errors.py").write_text("")
    (pkg / "seg" / "__init__.py").write_text("from .split import f\n")
    (pkg / "seg" / "split.py").write_text(
        "import numpy as np\nfrom .. import errors\n\ndef f():\n    from ..seg import split\n")
    got = {(i.source, i.target) for i in imports(pkg)}
    assert got == {("rbcvision.seg", "rbcvision.seg.split"),
                   ("rbcvision.seg.split", "numpy"),
                   ("rbcvision.seg.split", "rbcvision"),
                   ("rbcvision.seg.split", "rbcvision.errors"),
                   ("rbcvision.seg.split", "rbcvision.seg"),
                   ("rbcvision.seg.split", "rbcvision.seg.split")}
    assert area("rbcvision.seg.split") == area("rbcvision.seg") == "seg"
