"""The engine's import graph (every import in sweep/, those inside functions too) has no circle, but for the
registration of the tune's objectives (sweep/tune/objectives.py registers sweep/tune/steady.py's, which
imports `register` back)."""
from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1] / "sweep"
ALLOWED = [{"sweep.tune.objectives", "sweep.tune.steady"}]


def module_name(path: Path, root: Path = ROOT) -> str:
    parts = ["sweep", *path.relative_to(root).with_suffix("").parts]
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def import_graph(root: Path = ROOT) -> dict[str, set[str]]:
    """module -> the engine modules it imports (a package's name stands for its __init__.py)."""
    files = {module_name(p, root): p for p in sorted(root.rglob("*.py"))}
    graph: dict[str, set[str]] = {m: set() for m in files}
    for mod, path in files.items():
        package = mod if path.name == "__init__.py" else mod.rsplit(".", 1)[0]
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    base = package.split(".")[: len(package.split(".")) - node.level + 1]
                    source = ".".join(base + ([node.module] if node.module else []))
                else:
                    source = node.module or ""
                # `from pkg import name`: the submodule pkg.name where there is one, else pkg itself
                targets = [f"{source}.{a.name}" if f"{source}.{a.name}" in files else source for a in node.names]
            else:
                continue
            graph[mod] |= {t for t in targets if t in files and t != mod}
    return graph


def circles(graph: dict[str, set[str]]) -> list[set[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index, low, on, stack, out = {}, {}, set(), [], []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = set()
            while True:
                w = stack.pop()
                on.discard(w)
                comp.add(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(comp)

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_no_import_circle_outside_the_tune_registration():
    found = [c for c in circles(import_graph()) if c not in ALLOWED]
    assert not found, f"import circles in sweep/: {[sorted(c) for c in found]}"


def test_the_circle_finder_finds_a_circle(tmp_path):
    pkg = tmp_path / "sweep"
    (pkg / "a").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "a" / "__init__.py").write_text("")
    (pkg / "a" / "x.py").write_text("def f():\n    from ..b import g\n")
    (pkg / "b.py").write_text("from .a import x\n")
    (pkg / "c.py").write_text("from . import b\n")
    assert circles(import_graph(pkg)) == [{"sweep.a.x", "sweep.b"}]


def test_the_engine_fingerprint_follows_the_engine_folders(tmp_path, monkeypatch):
    """Every file that computes or stores values is in the engine's code hash, found by folder (a new file is
    covered without being listed anywhere): a line changed in the store, the input layer, the plan or the
    run changes it; an edit of a file that only reads and draws (the report, the tune, the CLI) does not."""
    import shutil

    import sweep.store.provenance as prov
    from sweep import registry

    model = registry.get_model("oscillator")
    copy = tmp_path / "sweep"
    shutil.copytree(prov.ENGINE, copy, ignore=shutil.ignore_patterns("__pycache__"))
    monkeypatch.setattr(prov, "ENGINE", copy)
    before = prov.code_fingerprint(model)
    assert before["engine_files"][0] == "sweep/model.py" and "sweep/compute/batch.py" in before["engine_files"]
    assert {"sweep/store/parts.py", "sweep/store/carry.py", "sweep/store/resume.py", "sweep/store/folder.py",
            "sweep/input/space.py", "sweep/execute/plan.py", "sweep/api.py"} <= set(before["engine_files"])
    assert not any(f.startswith(("sweep/report/", "sweep/tune/")) for f in before["engine_files"])
    for f in ("report/page.py", "tune/run.py", "cli.py"):
        (copy / f).write_text((copy / f).read_text() + "\n# a comment\n")
    assert prov.code_fingerprint(model)["engine_code_sha256"] == before["engine_code_sha256"]
    for f in ("store/resume.py", "input/study.py", "execute/plan.py", "api.py"):
        text = (copy / f).read_text()
        (copy / f).write_text(text + "\nX = 1\n")
        assert prov.code_fingerprint(model)["engine_code_sha256"] != before["engine_code_sha256"], f
        (copy / f).write_text(text)
    (copy / "compute" / "padding.py").write_text("PAD = 1\n")
    after = prov.code_fingerprint(model)
    assert after["engine_code_sha256"] != before["engine_code_sha256"]
    assert "sweep/compute/padding.py" in after["engine_files"]
    assert prov.differences(before, after) == [
        f"the engine's compute code (sweep/model.py, sweep/compute/*.py, sweep/execute/*.py, sweep/input/*.py, "
        f"sweep/store/*.py, sweep/__init__.py, sweep/api.py, sweep/errors.py, sweep/registry.py: sha256 "
        f"{before['engine_code_sha256'][:12]}... then, {after['engine_code_sha256'][:12]}... now)"]
