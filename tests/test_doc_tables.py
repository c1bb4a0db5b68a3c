"""Every table of docs/validation.md, docs/performance.md and docs/realtime.md is listed in
docs/tables.json, and none is older than the code it measures unless a waiver (reviewed up to a
commit, with its reason) says so (scripts/doc_tables.py)."""
from __future__ import annotations

import importlib.util
import json
import os
import subprocess

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
spec = importlib.util.spec_from_file_location("doc_tables", os.path.join(ROOT, "scripts", "doc_tables.py"))
DT = importlib.util.module_from_spec(spec)
spec.loader.exec_module(DT)


def _git_ok():
    r = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True)
    if r.returncode != 0:
        if os.environ.get("CI") == "true":
            pytest.fail("CI runs in a git checkout")
        pytest.skip("needs a git checkout (the tables' commits)")
    return r.stdout.strip()


def _docs():
    return {d: open(os.path.join(ROOT, d), encoding="utf-8").read() for d in DT.DOCS}


def test_no_table_is_unlisted_or_stale():
    _git_ok()
    listing = json.load(open(DT.LISTING))
    assert DT.problems(listing, _docs()) == []


def test_planted_unlisted_and_stale_tables_are_reported():
    head = _git_ok()
    first = subprocess.run(["git", "rev-list", "--max-parents=0", "HEAD"], cwd=ROOT, capture_output=True,
                           text=True).stdout.split()[0]
    doc = "docs/realtime.md"
    text = "# t\n\n| a | b |\n|---|---|\n| 1 | 2 |\n"
    # a table the listing does not know
    assert any("not in docs/tables.json" in p for p in DT.problems({"tables": []}, {doc: text}))
    entry = {"doc": doc, "header": "| a | b |", "occurrence": 0, "kind": "current", "command": "x",
             "commit": first, "measures": ["README.md"]}
    stale = DT.problems({"tables": [entry]}, {doc: text})
    assert any("stale" in p and "README.md" in p for p in stale), stale
    # a waiver reviewed up to an old commit has lapsed; one reviewed up to now holds
    lapsed = dict(entry, waiver={"checked_at": first, "reason": "r"})
    assert any("stale" in p for p in DT.problems({"tables": [lapsed]}, {doc: text}))
    if not DT.changed_since(head, ["README.md"]):
        held = dict(entry, waiver={"checked_at": head, "reason": "r"})
        assert DT.problems({"tables": [held]}, {doc: text}) == []
    # a listed table that is gone, and a current table without its command
    assert any("listed but not" in p for p in DT.problems({"tables": [entry]}, {doc: "# empty\n"}))
    bare = {k: v for k, v in entry.items() if k != "command"}
    assert any("needs its command" in p for p in DT.problems({"tables": [bare]}, {doc: text}))
