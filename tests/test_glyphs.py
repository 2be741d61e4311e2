"""The glyph library: every symbol present, strokes in a unit box, ordered with little pen-up travel."""
import json
import subprocess
import sys

import numpy as np
import pytest

from painter import glyphs as G
from painter.errors import InputError


@pytest.mark.parametrize("name", G.SYMBOLS + G.WORDS)
def test_every_glyph_has_strokes_in_the_unit_box(name):
    g = G.glyph(name)
    assert g.name == name and len(g.strokes) >= 1
    pts = np.vstack(g.strokes)
    assert pts.shape[1] == 2 and np.all(np.isfinite(pts))
    assert pts[:, 1].min() >= -0.15 and pts[:, 1].max() <= 1.05  # cap height 0..1 (Q's tail dips below)
    assert all(len(s) >= 2 for s in g.strokes)


def test_strokes_that_continue_each_other_are_one_stroke():
    # M, N, W, V are single pen-down paths in a person's hand; A is the two legs and the bar
    for name in "MNWV":
        assert len(G.glyph(name).strokes) == 1, name
    assert len(G.glyph("A").strokes) == 2


def test_ordering_never_adds_pen_up_travel_over_the_font_order():
    for name in G.LETTERS + G.DIGITS[1:]:  # (0 gets its slash after the font)
        raw = G._hershey_glyph(name, G.DEFAULT_FONT)
        raw_pen_up = sum(np.linalg.norm(b[0] - a[-1]) for a, b in zip(raw, raw[1:]))
        assert G.glyph(name).pen_up_length() <= raw_pen_up + 1e-9, name
    assert G.glyph("0").pen_up_length() < 0.2  # the slash starts where the oval ends


def test_single_curves_keep_the_writing_direction():
    s = G.glyph("S").strokes[0]
    assert s[0][1] > s[-1][1] and s[0][0] > s[-1][0]  # S starts top right, ends bottom left
    assert G.glyph("M").strokes[0][0][0] < 0.1  # M starts at its left leg


def test_zero_is_slashed_and_differs_from_letter_o():
    zero, o = G.glyph("0"), G.glyph("O")
    assert len(zero.strokes) == len(o.strokes) + 1
    slash = min(zero.strokes, key=len)
    d = slash[-1] - slash[0]
    assert abs(d[0]) > 0.3 and abs(d[1]) > 0.3  # diagonal


def test_metadata_lists_icao_signs_as_letters_with_meanings():
    meta = {m["name"]: m for m in G.metadata()}
    for name in ("V", "X", "N", "Y"):
        assert meta[name]["kind"] == "letter" and meta[name]["icao"] and meta[name]["meaning"]
    assert meta["arrow"]["kind"] == "sign" and "direction" in meta["arrow"]["meaning"]
    assert meta["SOS"]["kind"] == "word" and meta["heart"]["strokes"] == 1
    assert set(G.SYMBOLS) | {"SOS"} == set(meta)


def test_any_hershey_font_by_name_and_unknown_font_refused():
    g = G.glyph("K", "rowmans")
    assert len(g.strokes) >= 2
    with pytest.raises(InputError, match="unknown Hershey font"):
        G.glyph("K", "nosuchfont")


def test_tokenize_signs_and_bad_characters():
    assert G.tokenize("sos <heart>1") == ["S", "O", "S", " ", "heart", "1"]
    with pytest.raises(InputError, match="cannot paint"):
        G.tokenize("S?S")
    with pytest.raises(InputError, match="unknown sign"):
        G.tokenize("<star>")


def test_glyphs_cli_json():
    out = subprocess.run([sys.executable, "-m", "reader.cli", "glyphs", "--json"], capture_output=True, text=True)
    if out.returncode != 0 and "No module named" in out.stderr:
        pytest.skip("reader.cli is not runnable as a module")
    d = json.loads(out.stdout.strip().splitlines()[-1])
    names = {g["name"] for g in d["glyphs"]}
    assert {"A", "Z", "0", "9", "heart", "arrow", "SOS"} <= names
    assert all({"name", "strokes", "meaning"} <= set(g) for g in d["glyphs"])
