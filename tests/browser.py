"""Headless Chromium for the report tests: the page rendered on a closed network (any load from elsewhere
fails instead of being fetched), its DOM after plotly.js has drawn."""
from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

NO_CHROMIUM = "no Chromium on this machine (Debian: apt-get install chromium); the HTML is tested without it"


def chromium() -> str | None:
    return shutil.which("chromium") or shutil.which("chromium-browser") or shutil.which("google-chrome")


def browser_flags(profile: Path) -> list[str]:
    return [chromium(), "--headless=new", "--no-sandbox", "--disable-gpu", "--no-first-run",
            "--disable-background-networking", "--disable-component-update", "--disable-sync",
            "--host-resolver-rules=MAP * ~NOTFOUND", f"--user-data-dir={profile}"]


def render_dom(page: Path, profile: Path) -> str:
    return subprocess.run(browser_flags(profile) + ["--virtual-time-budget=10000", "--dump-dom", page.as_uri()],
                          capture_output=True, text=True, timeout=120).stdout


def figures_on_page(text: str) -> int:
    """The page's figures: its plotly divs and its images (the model's PNG figures)."""
    return len(re.findall(r"<div class='fig' data-kind=", text)) + text.count("<img ")


def rendered(dom: str) -> tuple[int, int] | None:
    """(figures drawn, figures on the page) as the page's script counted them; None: it never finished."""
    m = re.search(r'data-figures-rendered="(\d+)/(\d+)"', dom)
    return (int(m.group(1)), int(m.group(2))) if m else None
