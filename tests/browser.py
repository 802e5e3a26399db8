"""Headless Chromium for the report's tests (Debian's `chromium`; .ci/run installs it): a closed network,
the rendered DOM, a screenshot."""
from __future__ import annotations

import shutil
import subprocess
from pathlib import Path


def chromium() -> str | None:
    return shutil.which("chromium") or shutil.which("chromium-browser") or shutil.which("google-chrome")


def browser_flags(profile: Path) -> list[str]:
    """Headless Chromium on a closed network: any load from elsewhere fails instead of being fetched."""
    return [chromium(), "--headless=new", "--no-sandbox", "--disable-gpu", "--no-first-run",
            "--disable-background-networking", "--disable-component-update", "--disable-sync",
            "--host-resolver-rules=MAP * ~NOTFOUND", f"--user-data-dir={profile}"]


def render_dom(page: Path, profile: Path, size: str = "1400,900", fragment: str = "",
               shot: Path | None = None) -> str:
    """The DOM after the page's scripts ran (virtual time: timers and loads complete first); with `shot`,
    a screenshot of the first screen from the same load."""
    url = page.as_uri() + (f"#{fragment}" if fragment else "")
    extra = [f"--screenshot={shot}", "--hide-scrollbars"] if shot is not None else []
    return subprocess.run(browser_flags(profile) + [f"--window-size={size}", "--virtual-time-budget=10000",
                                                    *extra, "--dump-dom", url],
                          capture_output=True, text=True, timeout=300).stdout


def attributes(dom: str, tag_attr: str = "data-kind") -> list[dict]:
    """The data-* attributes of every element that has `tag_attr`, decoded (JSON where they hold JSON)."""
    import html
    import json
    import re

    out = []
    for m in re.finditer(r"<[a-z]+ ([^>]*" + re.escape(tag_attr) + r'="[^>]*)>', dom):
        attrs = {}
        for k, v in re.findall(r'(data-[\w-]+)="([^"]*)"', m.group(1)):
            v = html.unescape(v)
            try:
                attrs[k] = json.loads(v)
            except ValueError:
                attrs[k] = v
        out.append(attrs)
    return out


def body_attributes(dom: str) -> dict:
    return attributes(dom, "data-figures-rendered")[0]


def overlaps(a, b) -> bool:
    """Two [left, top, right, bottom] boxes share area."""
    return a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3]


NO_CHROMIUM = "no Chromium on this machine (Debian: apt-get install chromium); the HTML is tested without it"


def figures_on_page(text: str) -> int:
    """The page's figures: its interactive views (drawn by plotly.js) and its images (the model's PNGs)."""
    import re

    return len(re.findall(r"<section class='view' data-view=", text)) + text.count("<img ")


def rendered(dom: str) -> tuple[int, int] | None:
    """(figures drawn, figures on the page) as the page's script counted them; None: it never finished."""
    import re

    m = re.search(r'data-figures-rendered="(\d+)/(\d+)"', dom)
    return (int(m.group(1)), int(m.group(2))) if m else None
