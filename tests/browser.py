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


def render_dom(page: Path, profile: Path, size: str = "1400,900", fragment: str = "") -> str:
    """The DOM after the page's scripts ran (virtual time: timers and loads complete first)."""
    url = page.as_uri() + (f"#{fragment}" if fragment else "")
    return subprocess.run(browser_flags(profile) + [f"--window-size={size}", "--virtual-time-budget=10000",
                                                    "--dump-dom", url],
                          capture_output=True, text=True, timeout=180).stdout


def screenshot(page: Path, profile: Path, shot: Path, size: str = "1400,900", fragment: str = "") -> Path:
    url = page.as_uri() + (f"#{fragment}" if fragment else "")
    subprocess.run(browser_flags(profile) + [f"--window-size={size}", "--virtual-time-budget=10000",
                                             "--hide-scrollbars", f"--screenshot={shot}", url],
                   capture_output=True, timeout=180)
    return shot
