"""report.html of `cpgjax train` and `cpgjax paper`: parsed, its figures, video and table
present, every file it refers to beside it."""

from __future__ import annotations

import json
import subprocess
import sys
from html.parser import HTMLParser
from pathlib import Path

import pytest


class _Page(HTMLParser):
    def __init__(self):
        super().__init__()
        self.imgs, self.videos, self.tables, self.h1 = [], [], [], []
        self._row, self._cell, self._in_h1 = None, None, False

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "img":
            self.imgs.append(a["src"])
        elif tag == "source":
            self.videos.append(a["src"])
        elif tag == "table":
            self.tables.append([])
        elif tag == "tr":
            self._row = []
        elif tag in ("td", "th"):
            self._cell = ""
        elif tag == "h1":
            self._in_h1 = True

    def handle_endtag(self, tag):
        if tag in ("td", "th") and self._row is not None:
            self._row.append(self._cell)
            self._cell = None
        elif tag == "tr":
            self.tables[-1].append(self._row)
            self._row = None
        elif tag == "h1":
            self._in_h1 = False

    def handle_data(self, data):
        if self._cell is not None:
            self._cell += data
        if self._in_h1:
            self.h1.append(data)


def parse(path: Path) -> _Page:
    page = _Page()
    page.feed(path.read_text())
    page.close()
    for src in page.imgs + page.videos:
        assert not src.startswith(("/", "file:", "http")), src  # relative: the folder moves
        assert (path.parent / src).is_file(), f"{path.name} refers to missing {src}"
    return page


@pytest.mark.slow
def test_train_writes_report_html(tmp_path):
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "cpgjax", "train", "gallop", "--learner", "power"]
    cmd += ["--seeds", "2", "--trials", "2", "--seconds", "1", "--backend", "native"]
    cmd += ["--out", str(out), "--json"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    results = json.loads(proc.stdout)
    page = parse(out / "report.html")
    assert "ghostdog" in "".join(page.h1)
    assert {"returns.png", "progress.png", "limit_cycles.png", "snapshots.png"} <= set(page.imgs)
    assert page.videos == ["video.mp4"]
    (table,) = page.tables
    header, *rows = table
    assert header[:5] == ["seed", "accepted updates", "trials", "return before", "return after"]
    assert [r[0] for r in rows] == ["0", "1"]
    assert [float(r[4]) for r in rows] == pytest.approx(results["return_after"], abs=1e-3)


@pytest.mark.slow
def test_paper_writes_report_html(tmp_path):
    from cpgjax.experiments import paper

    paper.run_paper(
        tmp_path, backend="native", trials=1, seconds=0.3, only=["reshaping"], progress=False
    )
    page = parse(tmp_path / "report.html")
    assert {"reshaping/returns.png", "reshaping/snapshots.png"} <= set(page.imgs)
    assert page.videos == ["reshaping/video.mp4"]
    header, *rows = page.tables[0]
    assert header[0] == "experiment" and rows[0][0] == "reshaping, x0 = 1.05"


def test_cell_labels_contrast_with_their_cell():
    import matplotlib

    from cpgjax.experiments.report import contrast_text

    viridis = matplotlib.colormaps["viridis"]
    rdylgn = matplotlib.colormaps["RdYlGn"]
    assert contrast_text(viridis(0.0)) == "white"  # dark purple
    assert contrast_text(viridis(1.0)) == "black"  # yellow
    assert contrast_text(rdylgn(0.0)) == "white"  # dark red
    assert contrast_text(rdylgn(0.5)) == "black"  # pale yellow
    assert contrast_text((0.0, 0.0, 0.0, 1.0)) == "white"
    assert contrast_text((1.0, 1.0, 1.0)) == "black"
