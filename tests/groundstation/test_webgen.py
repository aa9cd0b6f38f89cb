"""The browser's generated convention files match the agent's tables (no hand copy)."""

from __future__ import annotations

from pathlib import Path

from groundstation.webgen import generated, main, sectors_js, stale
from onboard_agent.paths import WEB
from onboard_agent.sectors import SECTORS_DEG


def test_generated_web_files_are_current() -> None:
    assert stale() == [], "run: python -m groundstation.webgen"
    assert main(["--check"]) == 0


def test_sectors_js_carries_the_table(tmp_path: Path) -> None:
    text = sectors_js()
    for name, (lo, hi) in SECTORS_DEG.items():
        assert f'"{name}": [{lo:g}, {hi:g}]' in text
    assert (WEB / "js" / "sectors.js") in generated()
    assert stale(tmp_path) == [tmp_path / "js" / "sectors.js"]  # missing reads as stale


def test_heatmap_js_keeps_no_copy_of_the_table() -> None:
    js = (WEB / "js" / "heatmap.js").read_text()
    assert 'from "./sectors.js"' in js and "-45" not in js and "[-15, 15]" not in js
