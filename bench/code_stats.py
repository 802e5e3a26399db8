"""Size of the code: lines per module and the longest functions, per top-level folder (sweep, models,
bench, tests), read with the ast module; for repeated code use a clone detector alongside.

    python bench/code_stats.py [ROOT]
"""
from __future__ import annotations

import argparse
import ast
from pathlib import Path

FOLDERS = ("sweep", "models", "bench", "tests")


def stats(root: Path) -> tuple[list[tuple[int, str]], list[tuple[int, str]]]:
    """(lines, module) of every module and (lines, module:function) of every function under FOLDERS."""
    modules, functions = [], []
    for folder in FOLDERS:
        for path in sorted((root / folder).rglob("*.py")):
            src = path.read_text()
            name = str(path.relative_to(root))
            modules.append((len(src.splitlines()), name))
            for node in ast.walk(ast.parse(src)):
                if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                    functions.append((node.end_lineno - node.lineno + 1, f"{name}:{node.name}"))
    return modules, functions


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("root", nargs="?", default=".", help="the checkout (default: the current folder)")
    modules, functions = stats(Path(ap.parse_args().root))
    for folder in FOLDERS:
        n = sorted(k for k, m in modules if m.startswith(folder + "/"))
        print(f"{folder:7s} modules {len(n):3d}  lines {sum(n):6d}  median {n[len(n) // 2]:4d}  largest {n[-1]:4d}")
    print("largest modules:  ", ", ".join(f"{m} {k}" for k, m in sorted(modules, reverse=True)[:6]))
    print("longest functions:", ", ".join(f"{m} {k}" for k, m in sorted(functions, reverse=True)[:8]))
    print("functions over 60 lines:", sum(k > 60 for k, _ in functions), " over 40:", sum(k > 40 for k, _ in functions))


if __name__ == "__main__":
    main()
