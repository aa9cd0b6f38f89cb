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
    assert tmp_path / "js" / "sectors.js" in stale(tmp_path)  # missing reads as stale


def test_heatmap_js_keeps_no_copy_of_the_table() -> None:
    js = (WEB / "js" / "heatmap.js").read_text()
    assert 'from "./sectors.js"' in js and "-45" not in js and "[-15, 15]" not in js


def test_the_browser_decodes_heatmaps_with_the_protocol_layout() -> None:
    """stream.js reads the binary frame through the offsets generated from the struct: a
    field moved in HEATMAP_HEADER moves in the browser too."""
    from groundstation.webgen import heatmap_frame_js
    from onboard_agent.heatmap_frame import HEATMAP_HEADER

    text = heatmap_frame_js()
    assert f"HEATMAP_HEADER_BYTES = {HEATMAP_HEADER.size};" in text
    assert '"rows": 16, "cols": 18' in text and '"t": 8' in text
    js = (WEB / "js" / "stream.js").read_text()
    assert 'from "./heatmap_frame.js"' in js and "getUint16(16" not in js and "= 44" not in js
