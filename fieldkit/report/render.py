"""Render a :class:`~fieldkit.report.document.Report` as HTML, Markdown and JSON into one folder, atomically.

The folder holds ``report.html`` (self-contained: figures embedded as
base64 PNG, no script, no external resource, so it opens from a file with no
network), ``report.md`` with ``figures/*.png`` beside it (and, on request,
the same figures as SVG and PDF for a paper), and ``report.json`` with the
same numbers. Templates are jinja2 with autoescape on: every string
that came from a recording (topic names, frame ids, metadata) is escaped in
the HTML; in the Markdown, HTML-significant characters are escaped as
entities so a Markdown viewer that passes HTML through shows them as text.
"""

from __future__ import annotations

import base64
import html
from pathlib import Path
from typing import Any

from fieldkit.report.document import Number, Report

__all__ = ["render_html", "render_markdown", "write_report", "REPORT_FILES"]

REPORT_FILES = ("report.html", "report.md", "report.json")

_CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Helvetica,Arial,sans-serif;margin:2rem auto;max-width:62rem;
color:#222;line-height:1.45;padding:0 1rem}
h1{font-size:1.5rem;margin-bottom:.2rem}h2{font-size:1.15rem;border-bottom:1px solid #ddd;padding-bottom:.2rem;
margin-top:2rem}h3{font-size:1rem}
.meta{color:#666;font-size:.9rem}
table{border-collapse:collapse;margin:.5rem 0 1rem;font-size:.85rem}
th,td{border:1px solid #ddd;padding:.25rem .5rem;text-align:left;vertical-align:top}
th{background:#f4f4f4}td.n{text-align:right;font-variant-numeric:tabular-nums}
figure{margin:1rem 0}figure img{max-width:min(100%,48rem);height:auto;border:1px solid #eee}
figcaption{color:#555;font-size:.85rem}.note{color:#555;font-size:.85rem}
li.error{color:#a00}li.warning{color:#a60}
section.answer{background:#f5f8fc;border:1px solid #c9d5e6;border-radius:6px;padding:.2rem 1rem .6rem;margin-top:1rem}
section.answer h2{border-bottom:none;margin-top:.6rem}section.answer p{margin:.35rem 0}
section.answer table{font-size:.82rem;background:#fff}
"""

_HTML = """<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<meta http-equiv="Content-Security-Policy" content="default-src 'none'; img-src data:; style-src 'unsafe-inline'">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>{{ report.title }}</title>
<style>{{ css }}</style>
</head>
<body>
<h1>{{ report.title }}</h1>
<p class="meta">{{ report.kind }} result · {{ report.source }} · fieldkit {{ version }}</p>
{% for s in report.sections %}
<section{% if s.role %} class="{{ s.role }}"{% endif %}>
<h2>{{ s.title }}</h2>
{% for p in s.paragraphs %}<p>{% for c in p %}{{ cell(c) }}{% endfor %}</p>
{% endfor %}
{% if s.items %}<ul>{% for it in s.items %}<li>{% for c in it %}{{ cell(c) }}{% endfor %}</li>{% endfor %}</ul>
{% endif %}
{% for t in s.tables %}
<h3>{{ t.title }}</h3>
<table>
<thead><tr>{% for c in t.columns %}<th>{{ c }}</th>{% endfor %}</tr></thead>
<tbody>
{% for r in t.rows %}<tr>{% for c in r %}<td{% if c is number_cell %} class="n"{% endif %}>{{ cell(c) }}</td>
{% endfor %}</tr>
{% endfor %}</tbody>
</table>
{% if t.note %}<p class="note">{{ t.note }}</p>{% endif %}
{% endfor %}
{% for f in s.figures %}
<figure><img alt="{{ f.title }}" src="data:image/png;base64,{{ b64(f.png) }}" data-figure="{{ f.name }}">
<figcaption><b>{{ f.title }}.</b> {{ f.caption }}</figcaption></figure>
{% endfor %}
</section>
{% endfor %}
</body>
</html>
"""


def _env() -> Any:
    import jinja2
    from markupsafe import Markup, escape

    from fieldkit.safe_text import document

    def visible(value: Any) -> Any:  # every {{ }} of the page: no raw control character from a recording
        return value if isinstance(value, Markup) or not isinstance(value, str) else document(value)

    env = jinja2.Environment(autoescape=True, undefined=jinja2.StrictUndefined, trim_blocks=False, finalize=visible)

    def cell(c: Any) -> Any:
        if isinstance(c, Number):
            return Markup('<span class="num" data-key="{}">{}</span>').format(document(c.key), document(c.text))
        return escape(document("" if c is None else str(c)))

    env.globals.update(cell=cell, b64=lambda data: base64.b64encode(data).decode("ascii"))
    env.tests["number_cell"] = lambda c: isinstance(c, Number)
    return env


def render_html(report: Report) -> str:
    """The self-contained HTML page of ``report``."""
    from fieldkit import __version__

    return _env().from_string(_HTML).render(report=report, css=_CSS, version=__version__)


def _md(c: Any) -> str:
    from fieldkit.safe_text import document

    if isinstance(c, Number):
        return document(c.text)
    text = document("" if c is None else str(c))  # control characters (newlines too) visible, never raw
    return html.escape(text, quote=False).replace("|", "\\|")


def render_markdown(report: Report) -> str:
    """The Markdown page of ``report``; figures are linked as ``figures/<name>``."""
    from fieldkit import __version__

    out = [f"# {_md(report.title)}", "", f"*{_md(report.kind)} result · {_md(report.source)} · fieldkit "
           f"{__version__}*", ""]
    for s in report.sections:
        out += [f"## {_md(s.title)}", ""]
        for p in s.paragraphs:
            out += ["".join(_md(c) for c in p), ""]
        if s.items:
            out += [f"- {''.join(_md(c) for c in it)}" for it in s.items] + [""]
        for t in s.tables:
            out += [f"**{_md(t.title)}**", "", "| " + " | ".join(_md(c) for c in t.columns) + " |",
                    "|" + "|".join("---" for _ in t.columns) + "|"]
            out += ["| " + " | ".join(_md(c) for c in r) + " |" for r in t.rows]
            out += [""] + ([f"*{_md(t.note)}*", ""] if t.note else [])
        for f in s.figures:
            out += [f"![{_md(f.title)}](figures/{f.name})", "", f"*{_md(f.title)}.* {_md(f.caption)}", ""]
    return "\n".join(out).rstrip() + "\n"


def write_report(report: Report, out: str | Path, formats: tuple[str, ...] = ("png",)) -> Path:
    """Write ``out/report.{html,md,json}`` and ``out/figures/`` (each figure in every one of ``formats``:
    ``png``, ``svg``, ``pdf``); the folder is swapped in only when complete."""
    from fieldkit.atomic.owner import check_folder
    from fieldkit.atomic.store import replace_dir
    from fieldkit.errors import ConfigError
    from fieldkit.jsonutil import dumps
    from fieldkit.report.document import FIGURE_FORMATS

    bad = [f for f in formats if f not in FIGURE_FORMATS]
    if bad:
        raise ConfigError(f"figure format(s) {', '.join(map(repr, bad))}: choose among {', '.join(FIGURE_FORMATS)}")
    out = Path(out)
    check_folder(out, "report")  # only an earlier report fieldkit wrote, holding nothing else, is replaced
    names = [f.name for f in report.figures]
    if len(set(names)) != len(names):
        raise ValueError(f"two figures share a file name: {names}")
    with replace_dir(out, "report") as tmp:
        (tmp / "figures").mkdir()
        for f in report.figures:
            for fmt in dict.fromkeys(("png", *formats)):
                file, data = f.file(fmt)
                (tmp / "figures" / file).write_bytes(data)
        (tmp / "report.html").write_text(render_html(report), encoding="utf-8")
        (tmp / "report.md").write_text(render_markdown(report), encoding="utf-8")
        (tmp / "report.json").write_text(dumps(report.to_json()), encoding="utf-8")
    return out
