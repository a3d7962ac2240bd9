"""A self-contained HTML report: the summary and every plot, embedded as data URIs."""

from __future__ import annotations

import base64
import html
import tempfile
from pathlib import Path

from sphbench.analyze import format_summary
from sphbench.errors import RunFileError
from sphbench.plots import write_plots


def write_report(analysis, data: dict, path: Path) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        files = write_plots(analysis, Path(tmp))
        images = "\n".join(
            f'<figure><img alt="{f.stem}" src="data:image/png;base64,'
            f'{base64.b64encode(f.read_bytes()).decode()}"><figcaption>{f.stem}</figcaption>'
            "</figure>" for f in files)
    page = f"""<!doctype html>
<html><head><meta charset="utf-8"><title>sphbench report: {html.escape(data['file'])}</title>
<style>body{{font-family:sans-serif;max-width:60em;margin:2em auto}}
pre{{background:#f4f4f4;padding:1em}} img{{max-width:100%}}</style></head>
<body><h1>sphbench analysis</h1><pre>{html.escape(format_summary(data))}</pre>
{images}</body></html>
"""
    try:
        Path(path).write_text(page)
    except OSError as exc:
        raise RunFileError(f"{path}: cannot write the report ({exc})") from None
