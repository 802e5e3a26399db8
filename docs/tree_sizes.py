"""The size table of docs/architecture.md, from the tree as it is: `python docs/tree_sizes.py` prints it
(markdown), one row per folder of the engine (sweep/ itself: its top-level files) and one per other part
of the repository. Lines are all lines of the .py files (docstrings and blanks included); .js files of a
folder are counted beside them."""
from __future__ import annotations

from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OTHER = ("models", "tests", "bench")


def lines(path: Path) -> int:
    return len(path.read_text(encoding="utf-8").splitlines())


def row(label: str, files: list[Path], base: Path) -> str:
    py = [f for f in files if f.suffix == ".py"]
    js = [f for f in files if f.suffix == ".js"]
    sizes = sorted(((lines(f), f) for f in py), key=lambda t: (-t[0], t[1].name))
    largest = f"{sizes[0][1].relative_to(base).as_posix()} ({sizes[0][0]:,})" if sizes else ""
    extra = "; " + ", ".join(f"{f.name} {lines(f):,} lines" for f in js) if js else ""
    return f"| {label} | {len(py)} | {sum(n for n, _ in sizes):,} | {largest}{extra} |"


def table(root: Path = ROOT) -> str:
    engine = root / "sweep"
    out = ["| folder | .py files | lines | largest (lines) |", "|---|---|---|---|"]
    out.append(row("sweep/ (top level)", sorted(engine.glob("*.py")), engine))
    for d in sorted(p for p in engine.iterdir() if p.is_dir() and (p / "__init__.py").exists()):
        out.append(row(f"sweep/{d.name}/", sorted(f for f in d.rglob("*") if f.suffix in (".py", ".js")), d))
    every = sorted(f for f in engine.rglob("*.py"))
    out.append(f"| sweep/ in all | {len(every)} | {sum(lines(f) for f in every):,} | |")
    for name in OTHER:
        out.append(row(f"{name}/", sorted((root / name).rglob("*.py")), root / name))
    return "\n".join(out)


if __name__ == "__main__":
    print(table())
