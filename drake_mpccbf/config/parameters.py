"""Every parameter of a scenario, explained by the schema's own source: the guide's table and show-scenario's comments.

A field's explanation is its trailing comment in the dataclass, ending with its unit in brackets where it has
one (``dt: float = 0.1  # sample period (the paper's) [s]``); comment lines right above a field add detail, which
the table shows after it. A section is explained by its dataclass's docstring. The schema is the only place a
parameter is explained: ``parameter_table`` writes the table of docs/guide/scenarios.md from it, and
``commented_scenario`` the comments of ``drake-mpccbf show-scenario``.

    python -m drake_mpccbf.config.parameters docs/guide/scenarios.md     # rewrite the table in place
"""

import ast
import dataclasses as dc
import functools
import inspect
import io
import re
import sys
import textwrap
import tokenize
import typing
from pathlib import Path

import yaml
from pydrake.common.yaml import yaml_dump_typed

from drake_mpccbf.config.schema import Scenario, field_types, list_item_type

BEGIN = "<!-- parameters: begin (generated from drake_mpccbf/config/schema.py; do not edit) -->"
END = "<!-- parameters: end -->"
_UNIT = re.compile(r"\s*\[([^\[\]]+)\]$")


@dc.dataclass(frozen=True)
class Explanation:
    """A field's explanation: ``summary`` (its trailing comment, the unit taken off), ``unit`` ("" without one) and
    ``detail`` (the comment lines above it, "" without)."""

    summary: str
    unit: str = ""
    detail: str = ""

    def text(self) -> str:
        """The summary, then the detail."""
        return f"{self.summary}. {self.detail}" if self.detail else self.summary


@functools.cache
def explanations(schema: type) -> dict[str, Explanation]:
    """The explanation of each field of a dataclass, read from the comments of its source.

    Args:
      schema: the dataclass (``ControllerConfig``, say).

    Returns:
      Each field's explanation by its name (empty where the field has no comment).
    """
    source = textwrap.dedent(inspect.getsource(schema))
    comments: dict[int, str] = {}  # line -> comment text
    code_lines: set[int] = set()
    for token in tokenize.generate_tokens(io.StringIO(source).readline):
        if token.type == tokenize.COMMENT:
            comments[token.start[0]] = token.string.lstrip("#").strip()
        elif token.type not in (tokenize.NL, tokenize.NEWLINE, tokenize.INDENT, tokenize.DEDENT, tokenize.ENDMARKER):
            code_lines.update(range(token.start[0], token.end[0] + 1))
    result = {}
    for node in ast.parse(source).body[0].body:
        if not (isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name)):
            continue
        trailing = " ".join(comments[line] for line in range(node.lineno, node.end_lineno + 1) if line in comments)
        above, line = [], node.lineno - 1
        while line in comments and line not in code_lines:
            above.insert(0, comments[line])
            line -= 1
        unit = _UNIT.search(trailing)
        summary = trailing[: unit.start()] if unit else trailing
        result[node.target.id] = Explanation(summary, unit.group(1) if unit else "", " ".join(above))
    return result


def summary_line(schema: type) -> str:
    """The first paragraph of a dataclass's docstring, on one line (``code`` as `code`)."""
    return " ".join(inspect.cleandoc(schema.__doc__ or "").split("\n\n")[0].split()).replace("``", "`")


def _section(explained: Explanation, schema: type) -> Explanation:
    """A section's explanation: its field's own comment (``start``'s, ``goal``'s), else its dataclass's summary."""
    return explained if explained.summary else Explanation(summary_line(schema))


@dc.dataclass(frozen=True)
class Parameter:
    """One row of the table: a key (``controller.sqp.iterations``; ``obstacles.<i>.radius`` in a list), its
    default as YAML, and its explanation; a section (a dataclass) has no default and its docstring's summary."""

    key: str
    default: str
    explanation: Explanation
    section: bool = False


def _yaml_value(value: typing.Any) -> str:
    """``value`` as a YAML flow scalar or list, on one line."""
    text = yaml.safe_dump(value, default_flow_style=True, width=1_000_000, sort_keys=False).strip()
    return text.removesuffix("\n...").strip()


def parameters() -> list[Parameter]:
    """Every parameter of a scenario, in the schema's order, each section before its keys."""
    return _rows(Scenario, "", Scenario())


def _rows(schema: type, prefix: str, defaults: typing.Any) -> list[Parameter]:
    """The parameters of the dataclass ``schema`` whose keys start with ``prefix``, with ``defaults``' values."""
    tree = yaml.safe_load(yaml_dump_typed(defaults))
    rows = []
    for name, field_type in field_types(schema).items():
        key, explained = f"{prefix}{name}", explanations(schema)[name]
        item = list_item_type(field_type) if typing.get_origin(field_type) is list else None
        if dc.is_dataclass(field_type):
            rows.append(Parameter(key, "", _section(explained, field_type), section=True))
            rows += _rows(field_type, f"{key}.", getattr(defaults, name))
        elif item is not None and dc.is_dataclass(item):
            rows.append(Parameter(key, _yaml_value(tree[name]), explained))
            rows += _rows(item, f"{key}.<i>.", item())
        else:
            rows.append(Parameter(key, _yaml_value(tree[name]), explained))
    return rows


def _cell(text: str) -> str:
    return text.replace("|", "\\|")


def parameter_table() -> str:
    """The table of every scenario parameter (markdown): key, default, unit, meaning."""
    lines = ["| key | default | unit | meaning |", "|---|---|---|---|"]
    for p in parameters():
        key = f"**`{p.key}`**" if p.section else f"`{p.key}`"
        default = f"`{_cell(p.default)}`" if p.default else ""
        lines.append(f"| {key} | {default} | {_cell(p.explanation.unit)} | {_cell(p.explanation.text())} |")
    return "\n".join(lines)


def with_parameter_table(document: str) -> str:
    """A markdown document with the parameter table written between its markers.

    Args:
      document: the text, holding the ``BEGIN`` and ``END`` markers (ValueError without).

    Returns:
      The text with ``parameter_table()`` between the markers, in place of what was there.
    """
    start, end = document.find(BEGIN), document.find(END)
    if start < 0 or end < start:
        raise ValueError(f"the document has no '{BEGIN}' ... '{END}' markers")
    return f"{document[: start + len(BEGIN)]}\n{parameter_table()}\n{document[end:]}"


def _comment(explained: Explanation) -> str:
    unit = f" [{explained.unit}]" if explained.unit else ""
    return f"  # {explained.summary}{unit}" if explained.summary or unit else ""


def _commented(node: typing.Any, schema: typing.Any, indent: str, lines: list[str]) -> None:
    """Append the YAML of the dumped tree ``node`` of dataclass ``schema`` to ``lines``, a comment per key."""
    for name, field_type in field_types(schema).items():
        value, explained = node[name], explanations(schema)[name]
        item = list_item_type(field_type) if typing.get_origin(field_type) is list else None
        if dc.is_dataclass(field_type):
            lines.append(f"{indent}{name}:  # {_section(explained, field_type).summary}")
            _commented(value, field_type, indent + "  ", lines)
        elif item is not None and dc.is_dataclass(item) and value:
            lines.append(f"{indent}{name}:{_comment(explained)}")
            for entry in value:  # "- " in place of the indent of the entry's first key
                first = len(lines)
                _commented(entry, item, indent + "  ", lines)
                lines[first] = f"{indent}- {lines[first][len(indent) + 2 :]}"
        else:
            lines.append(f"{indent}{name}: {_yaml_value(value)}{_comment(explained)}")


def commented_scenario(scenario: Scenario) -> str:
    """The full YAML of a scenario, as ``drake-mpccbf show-scenario`` prints it.

    Args:
      scenario: the scenario.

    Returns:
      Every key written out, each with its explanation and unit as a comment (a section with its summary); it
      loads back to ``scenario``.
    """
    lines: list[str] = []
    _commented(yaml.safe_load(yaml_dump_typed(scenario)), Scenario, "", lines)
    return "\n".join(lines) + "\n"


def main(argv: list[str]) -> int:
    """Rewrite the parameter table in place.

    Args:
      argv: the markdown files to rewrite; none: docs/guide/scenarios.md.

    Returns:
      The exit code, 0.
    """
    for name in argv or ["docs/guide/scenarios.md"]:
        path = Path(name)
        path.write_text(with_parameter_table(path.read_text()))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
