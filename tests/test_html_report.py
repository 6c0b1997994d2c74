"""The single-file HTML diagnosis report: self-contained, complete, and drawn by a real headless browser."""

from __future__ import annotations

import io
import re
import shutil
from pathlib import Path

import numpy as np
import pytest

CHROMIUM = shutil.which("chromium") or ("/usr/bin/chromium" if Path("/usr/bin/chromium").exists() else None)
BROWSER_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update",
                "--disable-sync", "--no-first-run"]


@pytest.fixture(scope="module")
def diagnosis(tmp_path_factory):
    """A real diagnosis (the thesis's 53.4 g descent reconstruction, two candidates) with its reports."""
    from autolycus_mj.identification import diagnose
    from autolycus_mj.identification._src.reconstruction import load_thesis_descent

    out = tmp_path_factory.mktemp("diag")
    d = diagnose([load_thesis_descent()], out_dir=out, candidates=("buoyancy_depth", "buoyancy_offset"),
                 max_effects=1)
    return d, out


@pytest.fixture(scope="module")
def report_dir(diagnosis) -> Path:
    return diagnosis[1]


def test_report_is_one_self_contained_file(report_dir: Path) -> None:
    page = (report_dir / "report.html").read_text(encoding="utf-8")
    assert (report_dir / "report.md").is_file()  # the Markdown is kept
    # nothing outside the file: no scripts, no style sheets or images fetched from anywhere
    assert "<script" not in page and "<link" not in page
    srcs = re.findall(r'src="([^"]*)"', page)
    assert len(srcs) >= 4, srcs  # mismatch map, fitted, held-out, residuals
    assert all(s.startswith("data:image/png;base64,") for s in srcs)
    assert "http://" not in page and "https://" not in page
    for heading in ("Mismatch map", "Physics the model left out", "Residual correlates",
                    "Held-out NRMSE", "Measured vs simulated"):
        assert f"<h2>{heading}" in page, heading
    text = re.sub(r"<[^>]+>", " ", re.sub(r'src="data:[^"]+"', "", page))
    assert re.search(r"\bnan\b", text, re.I) is None  # missing numbers are shown as "–", never "nan"
    assert "+-" not in text
    # held-out table: worst (largest NRMSE after) first
    section = page.split("<h2>Held-out NRMSE")[1].split("</table>")[0]
    after = [float(row[4]) for row in re.findall(r"<tr[^>]*>" + r"<td[^>]*>([^<]*)</td>" * 6, section)
             if row[4] not in ("–",)]
    assert after and after == sorted(after, reverse=True), after


def test_report_plots_have_labelled_axes(diagnosis, tmp_path: Path, monkeypatch) -> None:
    """The overlays label time, invert the depth axis and carry a legend for the shaded bands."""
    from PIL import Image

    from autolycus_mj.identification._src import report

    figs: dict[str, object] = {}
    real_save = report._save

    def save(fig, path):
        figs[Path(path).name] = fig
        real_save(fig, path)

    monkeypatch.setattr(report, "_save", save)
    d, _ = diagnosis
    report.write_report(d, tmp_path)
    for name in ("fit_recordings.png", "holdout.png", "residuals.png"):
        img = np.asarray(Image.open(tmp_path / name).convert("L"), dtype=float)
        assert img.std() > 10, name  # drawn, not blank
        fig = figs[name]
        axes = [a for a in fig.axes if a.get_visible()]
        assert all(a.get_xlabel().startswith("t (s)") for a in axes if a.get_xlabel()), name
        assert any(a.get_xlabel().startswith("t (s)") for a in axes), name
    for name in ("fit_recordings.png", "holdout.png"):
        axes = [a for a in figs[name].axes if a.get_visible()]
        z_axes = [a for a in axes if a.get_title().endswith(": z (m)")]
        assert z_axes and all(a.yaxis_inverted() for a in z_axes), name  # depth grows downwards
        others = [a for a in axes if a not in z_axes]
        assert not any(a.yaxis_inverted() for a in others)
        labels = [t.get_text() for leg in figs[name].legends for t in leg.get_texts()]
        assert {"measured", "before", "after"} <= set(labels), labels
    hold_labels = [t.get_text() for leg in figs["holdout.png"].legends for t in leg.get_texts()]
    assert "held-out window" in hold_labels  # the shaded band is in the legend
    res_labels = [t.get_text() for a in figs["residuals.png"].axes if a.get_legend() for t in a.get_legend().get_texts()]
    assert "±2 sigma (noise)" in res_labels


@pytest.mark.skipif(CHROMIUM is None, reason="Chromium not installed (Debian: apt-get install -y chromium); "
                    "scripts/setup.sh installs it")
def test_report_renders_in_headless_chromium(report_dir: Path, tmp_path: Path) -> None:
    from PIL import Image
    from playwright.sync_api import sync_playwright

    outside: list[str] = []
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, args=BROWSER_ARGS)
        try:
            page = browser.new_page(viewport={"width": 1280, "height": 900})
            errors: list[str] = []
            page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)

            def route(r):
                if not r.request.url.startswith(("file://", "data:")):
                    outside.append(r.request.url)
                    return r.abort()
                return r.continue_()

            page.route("**/*", route)
            page.goto((report_dir / "report.html").as_uri(), wait_until="load")
            images = page.evaluate(
                "Array.from(document.images).map(i => [i.complete, i.naturalWidth, i.naturalHeight])")
            assert len(images) >= 4
            assert all(c and w > 100 and h > 100 for c, w, h in images), images  # every plot decoded
            rows = page.evaluate("document.querySelectorAll('table tr').length")
            assert rows > 3
            shot = page.screenshot(full_page=True)
        finally:
            browser.close()
    assert not outside, f"the report asked for something outside the file: {outside}"
    assert not errors, errors
    img = np.asarray(Image.open(io.BytesIO(shot)).convert("L"), dtype=float)
    assert img.shape[0] > 1500  # a long page: tables and plots
    assert img.std() > 20  # text and plots on the page, not a blank screen
    (tmp_path / "report.png").write_bytes(shot)


def test_effects_table_has_values_with_confidence_intervals(diagnosis) -> None:
    """The effects table: one row per named effect, each parameter with its 95 % CI (±), evidence columns."""
    import copy

    from autolycus_mj.identification._src.html_report import _effects_section

    d, _ = diagnosis
    d = copy.copy(d)
    d.effects = [{
        "name": "buoyancy_depth", "explanation": "buoyancy lost with depth below z0 (hull compression)",
        "parameters": {"dB_dz": 0.21, "z0": 1.48}, "ci": {"dB_dz": 0.03, "z0": None},
        "evidence": {"chi2_before": 5012.0, "chi2_after": 880.0, "n_residuals": 1200, "n_effective": 310.0,
                     "p_value": 1e-12, "delta_bic": -950.0, "fraction_of_misfit_explained": 0.82},
        "undecided_with": [],
    }]
    html = _effects_section(d)
    assert "<b>buoyancy_depth</b>" in html
    assert "<code>dB_dz</code> = 0.21 ± 0.03" in html  # value with its CI
    assert "<code>z0</code> = 1.48<" in html  # no CI: no ± shown, nothing invented
    assert "82 %" in html and "5012 → 880" in html and "1e-12" in html
