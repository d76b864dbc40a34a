"""Open an HTML report in Debian's headless Chromium (through chromedriver) and check it as a reader would meet it."""

import contextlib
import tempfile
from pathlib import Path
from urllib.parse import unquote

from tools import need_tool

__all__ = ["chromium", "check_report"]

CHROMIUM, CHROMEDRIVER = "/usr/bin/chromium", "/usr/bin/chromedriver"
FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--window-size=1400,1000")

# One round trip per page: every id, every link, every image's load state, the stylesheet applied.
_PAGE_FACTS = """
return {
  ids: Array.from(document.querySelectorAll('[id]')).map(e => e.id),
  links: Array.from(document.querySelectorAll('a[href]')).map(a => [a.getAttribute('href'), a.href]),
  images: Array.from(document.images).map(i => [i.getAttribute('src'), i.complete && i.naturalWidth > 0]),
  scripts: document.scripts.length,
  styled: getComputedStyle(document.querySelector('header')).backgroundColor,
};
"""


@contextlib.contextmanager
def chromium():
    """A WebDriver session of the system Chromium, in a fresh profile; fails under CI=true when either is missing."""
    need_tool("chromium")
    need_tool("chromedriver")
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    with tempfile.TemporaryDirectory() as profile:
        options = webdriver.ChromeOptions()
        options.binary_location = CHROMIUM
        for flag in (*FLAGS, f"--user-data-dir={profile}"):
            options.add_argument(flag)
        options.set_capability("goog:loggingPrefs", {"browser": "ALL"})
        driver = webdriver.Chrome(service=Service(CHROMEDRIVER), options=options)
        try:
            yield driver
        finally:
            driver.quit()


def check_report(driver, folder: Path) -> list[str]:
    """Every problem a reader would meet: a dangling link or anchor, a figure that does not load, a console error,
    anything fetched from outside the folder, a page without its stylesheet."""
    folder = Path(folder).resolve()
    problems, facts = [], {}
    for page in sorted(folder.rglob("*.html")):
        driver.get(page.as_uri())
        facts[page] = driver.execute_script(_PAGE_FACTS)
        for entry in driver.get_log("browser"):
            if entry.get("level") in ("SEVERE", "WARNING"):
                problems.append(f"{page.relative_to(folder)}: console {entry['level']}: {entry['message']}")
        f = facts[page]
        if f["styled"] in ("rgba(0, 0, 0, 0)", "transparent"):
            problems.append(f"{page.relative_to(folder)}: the stylesheet did not apply")
        if f["scripts"]:
            problems.append(f"{page.relative_to(folder)}: has {f['scripts']} script(s)")
        problems += [f"{page.relative_to(folder)}: figure {src} did not load" for src, ok in f["images"] if not ok]
    for page, f in facts.items():
        for raw, resolved in f["links"]:
            where = f"{page.relative_to(folder)}: link {raw}"
            if not resolved.startswith("file://"):
                problems.append(f"{where}: leaves the folder ({resolved})")
                continue
            path_part, _, anchor = resolved.removeprefix("file://").partition("#")
            target = Path(unquote(path_part))
            if target not in facts:
                problems.append(f"{where}: no such page in the report")
            elif anchor and anchor not in facts[target]["ids"]:
                problems.append(f"{where}: no anchor #{anchor} on {target.name}")
    return problems
