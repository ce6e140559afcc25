"""Check every internal link of a built HTML site: the target file exists, and so does its anchor.

Usage: ``python docs/check_links.py [docs/_build/html]`` (what ``.ci/docs-check`` runs).

Every ``href`` of every ``*.html`` page under the root that points to a local file (relative or
root-relative, with or without ``#anchor``, query strings ignored) is resolved against the page:
the file must exist inside the site, and an anchor must be an ``id`` (or an ``<a name>``) of the
target page. ``src`` attributes (images, scripts) must name existing files. External links
(``http:``, ``mailto:``, ...) are not followed. Prints one line per broken link, naming the page
and the link, then a one-line summary; exits 1 if anything is broken.
"""

from __future__ import annotations

import sys
from html.parser import HTMLParser
from pathlib import Path
from urllib.parse import unquote, urlsplit


class _PageParser(HTMLParser):
    """Collects a page's anchors (ids, ``<a name>``), its ``href`` links and its ``src`` files."""

    def __init__(self) -> None:
        super().__init__(convert_charrefs=True)
        self.anchors: set[str] = set()
        self.hrefs: list[str] = []
        self.srcs: list[str] = []

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        values = dict(attrs)
        if values.get("id"):
            self.anchors.add(values["id"])
        if tag == "a" and values.get("name"):
            self.anchors.add(values["name"])
        if tag in ("a", "link", "area") and values.get("href") is not None:
            self.hrefs.append(values["href"])
        if tag in ("img", "script", "source", "iframe") and values.get("src"):
            self.srcs.append(values["src"])

    handle_startendtag = handle_starttag


def _is_external(url: str) -> bool:
    parts = urlsplit(url)
    return bool(parts.scheme and parts.scheme != "file") or url.startswith("//")


def _parse(path: Path) -> _PageParser:
    parser = _PageParser()
    parser.feed(path.read_text(encoding="utf-8", errors="replace"))
    parser.close()
    return parser


def check_site(root: Path) -> tuple[int, int, list[str]]:
    """(pages checked, links checked, broken links as "page: link (why)")."""
    root = root.resolve()
    pages = sorted(root.rglob("*.html"))
    parsed = {page: _parse(page) for page in pages}
    broken: list[str] = []
    n_links = 0

    def target_of(page: Path, path: str) -> Path:
        path = unquote(path)
        base = root if path.startswith("/") else page.parent
        target = (base / path.lstrip("/")).resolve()
        if path.endswith("/") or target.is_dir():
            target = target / "index.html"
        return target

    for page in pages:
        info = parsed[page]
        name = page.relative_to(root).as_posix()
        for href in info.hrefs:
            if not href or _is_external(href):
                continue
            n_links += 1
            parts = urlsplit(href)
            target = target_of(page, parts.path) if parts.path else page
            if root not in target.parents and target != root:
                broken.append(f"{name}: {href} (outside the site)")
                continue
            if not target.is_file():
                broken.append(f"{name}: {href} (no file {target.relative_to(root).as_posix()})")
                continue
            anchor = unquote(parts.fragment)
            if anchor and target.suffix == ".html":
                if target not in parsed:
                    parsed[target] = _parse(target)
                if anchor not in parsed[target].anchors:
                    where = target.relative_to(root).as_posix()
                    broken.append(f"{name}: {href} (no anchor #{anchor} in {where})")
        for src in info.srcs:
            if _is_external(src) or src.startswith("data:"):
                continue
            n_links += 1
            target = target_of(page, urlsplit(src).path)
            if not target.is_file():
                broken.append(f"{name}: {src} (no file for src)")
    return len(pages), n_links, broken


def main(argv: list[str]) -> int:
    root = Path(argv[1] if len(argv) > 1 else "docs/_build/html")
    if not (root / "index.html").is_file():
        print(f"check_links: no built site at {root} (no index.html)")
        return 1
    n_pages, n_links, broken = check_site(root)
    for line in broken:
        print(f"broken link: {line}")
    print(f"check_links: {n_pages} pages checked, {n_links} links checked, {len(broken)} broken links")
    return 1 if broken else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
