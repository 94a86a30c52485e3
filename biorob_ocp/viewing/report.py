"""``report.html``: a run folder's table, plots and 3-D animation in one self-contained page
(images inlined, plotly's JavaScript embedded: it opens offline and can be mailed as one file)."""

from __future__ import annotations

import base64
import html
from pathlib import Path

from biorob_ocp.task.definition import Task
from biorob_ocp.viewing.animation import animation_figure, figure_html, read_motions

STYLE = """
body { font-family: system-ui, sans-serif; margin: 2em auto; max-width: 1200px; color: #222; }
table { border-collapse: collapse; font-size: 0.9em; margin: 1em 0; }
th, td { border: 1px solid #ccc; padding: 0.3em 0.6em; }
td:not(:first-child) { text-align: right; font-variant-numeric: tabular-nums; }
th { background: #f3f3f3; }
img { max-width: 100%; margin: 0.5em 0; border: 1px solid #eee; }
"""


def markdown_html(markdown: str) -> str:
    """The report tables' markdown (paragraphs and pipe tables) as HTML."""
    out, rows = [], []

    def flush():
        if rows:
            head, *body = rows
            out.append(
                "<table><tr>"
                + "".join(f"<th>{c}</th>" for c in head)
                + "</tr>"
                + "".join("<tr>" + "".join(f"<td>{c}</td>" for c in r) + "</tr>" for r in body)
                + "</table>"
            )
            rows.clear()

    for line in markdown.splitlines():
        if line.startswith("|"):
            cells = [html.escape(c.strip()) for c in line.strip().strip("|").split("|")]
            if not all(set(c) <= set("-:") for c in cells):
                rows.append(cells)
            continue
        flush()
        if line.strip():
            out.append(f"<p>{html.escape(line)}</p>")
    flush()
    return "\n".join(out)


def _image(path: Path) -> str:
    data = base64.b64encode(path.read_bytes()).decode()
    image = f'<img alt="{path.stem}" src="data:image/png;base64,{data}">'
    return f"<figure>{image}<figcaption>{path.name}</figcaption></figure>"


def write_report(folder: Path, task: Task, title: str, markdown: str) -> Path:
    """Write ``folder/report.html`` from the runs and PNG plots already in ``folder``."""
    figure = figure_html(animation_figure(task, read_motions(folder, task.robot.n)), full_html=False)
    images = "\n".join(_image(p) for p in sorted(folder.glob("*.png")))
    page = (
        f"<!DOCTYPE html>\n<html><head><meta charset='utf-8'><title>{html.escape(title)}</title>"
        f"<style>{STYLE}</style></head><body>\n<h1>{html.escape(title)}</h1>\n"
        f"<p>task <code>{html.escape(str(task.path))}</code>, robot {html.escape(task.robot.name)}</p>\n"
        f"{markdown_html(markdown)}\n<h2>Animation</h2>\n<p>Each method's plan; its closed-loop simulation, "
        f"where run, as a ghost. Play, pause or drag the timeline; click a method in the legend to hide it."
        f"</p>\n{figure}\n<h2>Plots</h2>\n{images}\n</body></html>\n"
    )
    target = Path(folder) / "report.html"
    target.write_text(page)
    return target
