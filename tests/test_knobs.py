"""Settings on the command line (harness.scoring.knobs): ``--methods 'ssct[cone_steps=3],sslr'``."""

import re

import pytest
from report_fakes import fake_case, fake_method

from harness.errors import HarnessError
from harness.io.method_names import family, is_variant, knobs, preset, split_name
from harness.report.common import label, method_order
from harness.scoring import compare as C
from harness.scoring.knobs import parse_item, split_items, with_knobs
from harness.scoring.plugins import resolve_methods
from ssct.methods import PAPER, SSCTSettings, SSLRSettings


def test_items_split_outside_brackets_and_parse():
    assert split_items("ssct[cone_steps=3,thickness=0.05], sslr", "method") == [
        "ssct[cone_steps=3,thickness=0.05]",
        "sslr",
    ]
    assert parse_item("ssct[cone_steps=3, thickness=0.05]") == ("ssct", {"cone_steps": "3", "thickness": "0.05"})
    assert parse_item("hzct@paper") == ("hzct@paper", {})
    for text, words in [
        ("ssct[cone_steps=3", "unclosed '['"),
        ("ssct]", "unbalanced ']'"),
        ("ssct,,sslr", "empty item"),
    ]:
        with pytest.raises(HarnessError, match=re.escape(words)):
            split_items(text, "method")
    for item, words in [
        ("ssct[cone_steps]", "'cone_steps' is not knob=value"),
        ("ssct[a=1,a=2]", "knob 'a' given twice"),
        ("ssct[a=1]x", "name[knob=value"),
        ("[a=1]", "name[knob=value"),
    ]:
        with pytest.raises(HarnessError, match=re.escape(words)):
            parse_item(item)


def test_a_variant_runs_at_its_knobs_only_and_is_named_canonically():
    methods = resolve_methods("ssct[thickness=0.05,cone_steps=3],sslr,hzct@paper[max_iterations=8,end_hit=true]")
    # named with the knobs in the settings class's order (the shared hit-validation knobs first)
    assert list(methods) == ["ssct[thickness=0.05,cone_steps=3]", "sslr", "hzct@paper[end_hit=true,max_iterations=8]"]
    v = methods["ssct[thickness=0.05,cone_steps=3]"]
    assert v.default_settings() == SSCTSettings(cone_steps=3, thickness=0.05)
    assert v.sweep() == [v.default_settings()]
    p = methods["hzct@paper[end_hit=true,max_iterations=8]"].default_settings()
    assert p.max_iterations == 8 and p.end_hit is True and p.cone_angle == PAPER["hzct"].cone_angle
    assert resolve_methods("sslr[thickness=inf]")["sslr[thickness=inf]"].default_settings() == SSLRSettings(
        thickness=float("inf")
    )


@pytest.mark.parametrize(
    "text, words",
    [
        ("ssct[nope=1]", "'ssct[nope=1]': unknown knob 'nope'; ssct's knobs: thickness, border_fade, "),
        ("ssct[cone_steps=-1]", "'ssct[cone_steps=-1]': SSCTSettings.cone_steps must be >= 1, got -1"),
        ("ssct[cone_steps=x]", "cone_steps is a whole number, got 'x'"),
        ("ssct[end_hit=maybe]", "end_hit is true or false, got 'maybe'"),
        ("ssct[thickness=nan]", "thickness is a number, got NaN"),
        ("ssct[footprint=box]", "footprint must be one of 'gaussian', 'log2', got 'box'"),
        ("ssct[cone_steps=3],ssct[cone_steps=3]", "duplicate method 'ssct[cone_steps=3]'"),
        ("nope[a=1]", "unknown method 'nope'"),
    ],
)
def test_bad_knobs_are_named(text, words):
    with pytest.raises(HarnessError, match=re.escape(words)):
        resolve_methods(text)


@pytest.mark.parametrize("command", ["compare", "bench", "temporal"])
@pytest.mark.parametrize("item", ["ssct[nope=1]", "ssct[cone_steps=-1]"])
def test_every_command_refuses_a_bad_knob_in_one_line(cli, tmp_path, command, item):
    out = tmp_path / "out"
    r = cli([command, "--methods", item, "--out", out])
    assert r.rc == 2, r.err
    assert len(r.err.strip().splitlines()) == 1 and item in r.err, r.err
    assert not out.exists()


def test_the_name_grammar_and_labels():
    assert split_name("ssct@paper[cone_steps=3]") == ("ssct", "paper", "cone_steps=3")
    assert (family("ssct[a=1]"), preset("ssct[a=1]"), knobs("ssct[a=1]")) == ("ssct", "", "a=1")
    assert not is_variant("ssct") and is_variant("ssct@paper") and is_variant("ssct[a=1]")
    assert label("ssct[cone_steps=3]") == "SSCT [cone_steps=3]" and label("ssct@paper") == "SSCT @paper"
    assert method_order(["ssct[a=1]", "sslr", "ssct"]) == ["ssct", "ssct[a=1]", "sslr"]


def test_a_variant_is_a_result_of_its_own_in_results_json():
    spec, _ = fake_case("floor", 40, 32)
    base = fake_method("mine")
    v = with_knobs(base, "mine", {"steps": "4"}, "mine[steps=4]")
    comp = C.compare([spec], {"mine": base, v.name: v}, runs=1, progress=False)
    entries = {e["method"]: e for e in comp.data["results"]}
    assert set(entries) == {"mine", "mine[steps=4]"}
    assert entries["mine[steps=4]"]["settings"]["steps"] == 4
    # its sweep is its own setting (and, like a preset's, the cone-step points of a glossy case)
    assert {e["settings"]["steps"] for e in comp.data["sweep"] if e["method"] == "mine[steps=4]"} == {4}
