"""The ``env-table`` directive: the keyword arguments of every Gymnasium ID, read from the registry.

The tables are generated at build time from :mod:`penguin_envs`, never copied by hand::

    ```{env-table}
    ```

renders, for every ID of :data:`penguin_envs.ENV_IDS`, a heading and a table of
``penguin_envs.default_config(env_id)`` (keyword argument, default value). An argument restricts
the output to one family or to some IDs::

    ```{env-table} mpe
    ```

    ```{env-table} Racetrack-v0 Roundabout-v0
    ```

Options: ``:heading-level:`` (default 3) is the Markdown level of each ID's heading. The directive
writes MyST Markdown (a heading and a ``list-table`` per ID), so it belongs in ``.md`` pages.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from docutils import nodes
from docutils.parsers.rst import directives
from docutils.statemachine import StringList
from sphinx.application import Sphinx
from sphinx.util.docutils import SphinxDirective

# A nested config (highway's `observation`, `action`) is written on one line up to this length,
# else one `key: value` per line.
_INLINE_LIMIT = 60


def format_value(value: Any) -> str:
    """A default value as Python source, readably: ``(0.3, 0.0)``, ``inf``, ``None``, ``1/3`` as
    its float, nested dicts as ``{key: value, ...}``."""
    if isinstance(value, float):
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(round(value, 6)) if value != round(value, 6) else repr(value)
    if isinstance(value, tuple):
        inner = ", ".join(format_value(v) for v in value)
        return f"({inner},)" if len(value) == 1 else f"({inner})"
    if isinstance(value, list):
        return "[" + ", ".join(format_value(v) for v in value) + "]"
    if isinstance(value, Mapping):
        return "{" + ", ".join(f"{k!r}: {format_value(v)}" for k, v in value.items()) + "}"
    return repr(value)


def _value_lines(value: Any) -> list[str]:
    """The lines of one table cell: a long nested dict gets one ``key: value`` per line."""
    text = format_value(value)
    if isinstance(value, Mapping) and len(text) > _INLINE_LIMIT:
        return [f"{k}: {format_value(v)}" for k, v in value.items()]
    return [text]


def _code(text: str) -> str:
    """Inline code in Markdown, with enough backticks for the text."""
    fence = "``" if "`" in text else "`"
    return f"{fence}{text}{fence}" if fence == "`" else f"{fence} {text} {fence}"


def config_table(env_id: str, config: Mapping[str, Any]) -> list[str]:
    """Markdown lines of a two-column list-table (keyword argument, default) of one ID's config."""
    lines = [
        "```{list-table}",
        ":header-rows: 1",
        ":widths: 30 70",
        ":class: env-table",
        "",
        "* - keyword argument",
        "  - default",
    ]
    for key, value in config.items():
        cell = _value_lines(value)
        lines.append(f"* - {_code(str(key))}")
        lines.append(f"  - {_code(cell[0])}")
        for more in cell[1:]:  # one paragraph per line of a long nested dict
            lines += ["", f"    {_code(more)}"]
    lines.append("```")
    return lines


class EnvTableDirective(SphinxDirective):
    """``{env-table} [mpe | highway | ID ...]``: a heading and a config table per ID."""

    optional_arguments = 64
    has_content = False
    option_spec = {"heading-level": directives.positive_int}

    def run(self) -> list[nodes.Node]:
        import penguin_envs

        every = list(penguin_envs.ENV_IDS)
        families = {family.name: list(family.ids) for family in penguin_envs.FAMILIES}
        if not self.arguments:
            ids = every
        elif len(self.arguments) == 1 and self.arguments[0] in families:
            ids = families[self.arguments[0]]
        else:
            unknown = [a for a in self.arguments if a not in every]
            if unknown:
                raise self.error(f"env-table: unknown IDs {unknown}; registered: {every}")
            ids = list(self.arguments)

        level = self.options.get("heading-level", 3)
        lines: list[str] = []
        for env_id in ids:
            lines += [
                f"{'#' * level} {_code(env_id)}",
                "",
                f"Defaults of {_code(env_id)}; every key is a keyword argument of "
                "`gymnasium.make`, `penguin_envs.parallel_env` and `penguin_envs.make_vec_env`:",
                "",
                *config_table(env_id, penguin_envs.default_config(env_id)),
                "",
            ]
        # Rendered by the page's own parser (MyST) with headings allowed, so that each ID is a
        # real section: in the page's table of contents, with an anchor others can link to. MyST
        # attaches the sections to the page's section tree itself; what is left in `parsed`
        # (nothing, when the text starts with a heading) is returned in place.
        parsed = nodes.container()
        text = StringList(lines, source=self.get_source_info()[0])
        self.state.nested_parse(text, self.content_offset, parsed, match_titles=True)
        return list(parsed.children)


def setup(app: Sphinx) -> dict[str, Any]:
    app.add_directive("env-table", EnvTableDirective)
    return {"version": "1.0", "parallel_read_safe": True, "parallel_write_safe": True}
