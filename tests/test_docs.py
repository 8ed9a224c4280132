"""The docs against the code: what can be read off the code is
checked here, so that a renamed option, a new trace or provenance key, or a cut
description shows up as a failing test instead of a drifted page."""
import re
import subprocess
import sys
from pathlib import Path

import pytest

DOCS = Path(__file__).resolve().parents[1] / "docs"


def _options(parser) -> list[str]:
    return [s for a in parser._actions for s in a.option_strings
            if s.startswith("--") and s != "--help"]


def _usage_block(text: str) -> str:
    return text.split("```")[1]          # the first code block of the page


@pytest.mark.parametrize("name", ["summary", "tasks"])
def test_ensemble_usage_lists_every_option(name):
    from pyflow.ensemble.listing import tasks_parser
    from pyflow.ensemble.summary import summary_parser
    parser = summary_parser() if name == "summary" else tasks_parser()
    block = _usage_block((DOCS / "ensemble.md").read_text())
    line = " ".join(x for x in block.splitlines()
                    if f"pyflow.ensemble {name}" in x or x.startswith("    ["))
    missing = [o for o in _options(parser) if o not in block]
    assert not missing, (name, missing, line)


def test_store_md_lists_every_trace_with_its_meaning_and_every_provenance_key():
    from pyflow.ensemble.provenance import provenance
    from pyflow.store import TRACE_NAMES
    text = (DOCS / "store.md").read_text()
    traces = text[text.index("    traces/"):text.index("    snapshots/t")]
    for name in TRACE_NAMES:
        assert re.search(rf"^\s+{name}\b", traces, re.M) or re.search(
            rf"\b{name}\b.*\[", traces), name
    for key in list(provenance(None, 1)) + ["config_canonical", "idle_fraction",
                                              "extensions"]:
        assert key in text, key


def test_plot_list_gives_each_figure_its_whole_description():
    from pyflow import plot
    r = subprocess.run([sys.executable, "-m", "pyflow.plot", "--list"], capture_output=True,
                       text=True)
    assert r.returncode == 0
    out = " ".join(r.stdout.split())
    for name, fn in plot.FIGURES.items():
        first = " ".join(fn.__doc__.strip().split("\n\n")[0].split())
        assert f"{name} {first}" in out, name


def test_the_default_jobs_time_is_stated_once():
    """The default config's comment points to docs/ensemble.md, which states the time
    (measured: docs/benchmarks.md), so the two cannot disagree."""
    from pyflow.ensemble.config import DEFAULT_CONFIG
    assert not re.search(r"\b(minute|seconds?|\d+ s)\b", DEFAULT_CONFIG), DEFAULT_CONFIG
    assert "docs/ensemble.md" in DEFAULT_CONFIG
    text = (DOCS / "ensemble.md").read_text()
    assert re.search(r"takes about [\d.]+ (s|min) on 2 ranks", text)
