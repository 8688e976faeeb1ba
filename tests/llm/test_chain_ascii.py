"""The chain grammar is ASCII: non-ASCII digits and Unicode line breaks are refused by the parser and by the
regular expression the constrained decoder follows."""

import numpy as np
import pytest
import regex

from align2act.llm.chain import Chain, Hazard, grammar_regex, parse, render


def _answer() -> str:
    chain = Chain("follow_lane", "keep", (Hazard(3, "front", 2.4, 1.5, "hazard"),), "none", None, "below", "keep",
                  "proceed")
    poses = np.column_stack([np.arange(1, 17) * 4.0, np.zeros(16), np.zeros(16)])
    return render(chain, poses, "ego")


def test_the_ascii_answer_parses():
    got = parse(_answer(), "ego")
    assert got, got
    assert got.hazards[0].index == 3
    assert regex.fullmatch(grammar_regex("ego"), _answer()) is not None


@pytest.mark.parametrize("old, new, why", [
    ("a3 ", "a\u0663 ", "Arabic-Indic three as an agent index"),
    ("\n40 0 0\n", "\n4\u0660 0 0\n", "Arabic-Indic zero inside a pose number"),
    ("\n40 0 0\n", "\n\uff14\uff10 0 0\n", "fullwidth digits"),
    ("Action: proceed\n", "Action: proceed\u2028", "U+2028 as a line break"),
    ("Action: proceed\n", "Action: proceed\u0085", "NEL as a line break"),
    ("Action: proceed\n", "Action: proceed\u000b", "vertical tab as a line break"),
    ("Plan: follow_lane keep\n", "Plan: follow_lane keep\u00a0\n", "a no-break space stripped as a blank"),
])
def test_non_ascii_is_refused(old, new, why):
    text = _answer()
    assert old in text
    bad = text.replace(old, new, 1)
    assert not parse(bad, "ego"), why
    assert regex.fullmatch(grammar_regex("ego"), bad) is None, why


def test_ascii_line_breaks_still_accepted():
    text = _answer()
    assert parse(text.replace("\n", "\r\n"), "ego")
    assert parse(text + "\n\n", "ego")


def test_unicode_digits_would_have_matched_backslash_d():
    # the reason for [0-9]: Python's \d takes every decimal digit in Unicode
    assert regex.fullmatch(r"\d", "\u0663") is not None
    assert regex.fullmatch(r"[0-9]", "\u0663") is None
