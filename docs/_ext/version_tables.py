"""The ``version-table`` directive: supported ranges and resolved versions, read from the repository.

::

    ```{version-table}
    :extras: dev plots docs
    ```

renders one row per direct dependency of ``setup.cfg`` (``install_requires`` plus the requirements
of the extras named), with its range and the version pinned in ``requirements/oldest.txt``
(``make test-oldest``), ``requirements/lock.txt`` (the lock, ``make test``) and
``requirements/latest.txt`` (``make test-latest``). A file that does not pin a package shows "-".
"""

from __future__ import annotations

import configparser
import re
from pathlib import Path
from typing import Any

from docutils import nodes
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name
from sphinx.application import Sphinx
from sphinx.util.docutils import SphinxDirective

ROOT = Path(__file__).resolve().parents[2]
COLUMNS = (
    ("`make test-oldest`", "requirements/oldest.txt"),
    ("the lock (`make test`)", "requirements/lock.txt"),
    ("`make test-latest`", "requirements/latest.txt"),
)
_PIN = re.compile(r"^([A-Za-z0-9][A-Za-z0-9._-]*)==([^\s;]+)")


def _requirements(text: str) -> list[Requirement]:
    lines = (line.split("#", 1)[0].strip() for line in text.splitlines())
    return [Requirement(line) for line in lines if line]


def direct_dependencies(extras: list[str]) -> list[Requirement]:
    """``install_requires`` and the named extras of ``setup.cfg``, first occurrence of each name."""
    cfg = configparser.ConfigParser()
    cfg.read(ROOT / "setup.cfg")
    reqs = _requirements(cfg.get("options", "install_requires", fallback=""))
    for extra in extras:
        reqs += _requirements(cfg.get("options.extras_require", extra, fallback=""))
    seen: set[str] = set()
    unique = []
    for req in reqs:
        if canonicalize_name(req.name) not in seen:
            seen.add(canonicalize_name(req.name))
            unique.append(req)
    return unique


def pins(path: Path) -> dict[str, str]:
    """``name==version`` lines of a pip requirements file, by canonical name."""
    if not path.exists():
        return {}
    found = {}
    for line in path.read_text().splitlines():
        match = _PIN.match(line)
        if match:
            found[canonicalize_name(match[1])] = match[2]
    return found


def _entry(text: str, literal: bool = False) -> nodes.entry:
    para = nodes.paragraph()
    para += nodes.literal(text, text) if literal else nodes.Text(text)
    return nodes.entry("", para)


def _header_entry(text: str) -> nodes.entry:
    # `name` in a header becomes a literal, the rest plain text
    para = nodes.paragraph()
    for i, part in enumerate(text.split("`")):
        if part:
            para += nodes.literal(part, part) if i % 2 else nodes.Text(part)
    return nodes.entry("", para)


class VersionTableDirective(SphinxDirective):
    has_content = False
    option_spec = {"extras": lambda arg: (arg or "").split()}

    def run(self) -> list[nodes.Node]:
        self.env.note_dependency(str(ROOT / "setup.cfg"))
        columns = []
        for title, rel in COLUMNS:
            self.env.note_dependency(str(ROOT / rel))
            columns.append((title, pins(ROOT / rel)))

        table = nodes.table(classes=["version-table"])
        group = nodes.tgroup(cols=2 + len(columns))
        table += group
        for width in (22, 18) + (20,) * len(columns):
            group += nodes.colspec(colwidth=width)
        head = nodes.thead()
        group += head
        row = nodes.row()
        for title in ["package", "range (`setup.cfg`)"] + [title for title, _ in columns]:
            row += _header_entry(title)
        head += row
        body = nodes.tbody()
        group += body
        for req in direct_dependencies(self.options.get("extras", [])):
            name = canonicalize_name(req.name)
            row = nodes.row()
            row += _entry(req.name)
            row += _entry(str(req.specifier) or "any", literal=True)
            for _, pinned in columns:
                row += _entry(pinned.get(name, "-"))
            body += row
        return [table]


def setup(app: Sphinx) -> dict[str, Any]:
    app.add_directive("version-table", VersionTableDirective)
    return {"version": "1.0", "parallel_read_safe": True, "parallel_write_safe": True}
