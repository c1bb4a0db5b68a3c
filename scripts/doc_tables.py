"""Which tables of docs/validation.md, docs/performance.md and docs/realtime.md are older than
the code they measure.

``docs/tables.json`` lists every table (its doc, header row and occurrence of that header) with
its kind: ``descriptive`` (no figures), ``history`` (before/after rows that each name the commit
they measured: a record, not a figure of the current code) or ``current`` (figures of the code
as it is: the ``command`` that writes them, the ``commit`` they ran on, the paths they
``measure``). A current table is stale when a measured path changed since its commit, unless its
``waiver`` names the commit up to which the staleness was reviewed (``checked_at``) and a reason;
a waiver lapses as soon as a measured path changes after ``checked_at``.

Usage: python scripts/doc_tables.py        (prints the stale tables; exit 1 if any)
"""
from __future__ import annotations

import json
import os
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DOCS = ("docs/validation.md", "docs/performance.md", "docs/realtime.md")
LISTING = os.path.join(ROOT, "docs", "tables.json")
KINDS = ("descriptive", "history", "current")


def tables_in(text: str) -> list[tuple[str, int, int]]:
    """(header row, occurrence of that header, line) of every markdown table in ``text``."""
    lines = text.split("\n")
    seen: dict[str, int] = {}
    out = []
    for i in range(len(lines) - 1):
        if lines[i].startswith("|") and lines[i + 1].startswith("|---") and (i == 0 or not lines[i - 1].startswith("|")):
            header = lines[i].strip()
            out.append((header, seen.get(header, 0), i + 1))
            seen[header] = seen.get(header, 0) + 1
    return out


def _git(*args, root=ROOT) -> subprocess.CompletedProcess:
    return subprocess.run(["git", *args], cwd=root, capture_output=True, text=True)


def changed_since(commit: str, paths, root=ROOT) -> list[str]:
    """The measured paths that differ between ``commit`` and the working tree."""
    r = _git("diff", "--name-only", commit, "--", *paths, root=root)
    if r.returncode != 0:
        raise ValueError(f"git diff against {commit}: {r.stderr.strip()}")
    return [p for p in r.stdout.split("\n") if p]


def problems(listing: dict, docs: dict[str, str], root=ROOT) -> list[str]:
    """Every table missing from the listing, listed but absent, or stale (see the module doc)."""
    out = []
    entries = listing["tables"]
    keys = {(e["doc"], e["header"], e.get("occurrence", 0)): e for e in entries}
    for doc, text in docs.items():
        for header, occ, line in tables_in(text):
            if (doc, header, occ) not in keys:
                out.append(f"{doc}:{line}: table not in docs/tables.json: {header[:60]}")
    present = {(doc, h, o) for doc, text in docs.items() for h, o, _ in tables_in(text)}
    for e in entries:
        key = (e["doc"], e["header"], e.get("occurrence", 0))
        where = f"{e['doc']} table '{e['header'][:50]}'"
        if key not in present:
            out.append(f"{where}: listed but not in the doc")
            continue
        if e["kind"] not in KINDS:
            out.append(f"{where}: kind {e['kind']!r} not one of {KINDS}")
            continue
        if e["kind"] != "current":
            continue
        if not e.get("command") or not e.get("commit") or not e.get("measures"):
            out.append(f"{where}: a current table needs its command, commit and measured paths")
            continue
        changed = changed_since(e["commit"], e["measures"], root)
        if not changed:
            continue
        w = e.get("waiver")
        if w and w.get("reason") and w.get("checked_at") and not changed_since(w["checked_at"], e["measures"], root):
            continue
        out.append(f"{where}: stale: {', '.join(changed[:3])}{' ...' if len(changed) > 3 else ''} changed since "
                   f"{e['commit'][:10]} (rerun: {e['command']})")
    return out


def main() -> int:
    if _git("rev-parse", "HEAD").returncode != 0:
        print("doc_tables: not a git checkout", file=sys.stderr)
        return 2
    listing = json.load(open(LISTING))
    docs = {d: open(os.path.join(ROOT, d), encoding="utf-8").read() for d in DOCS}
    found = problems(listing, docs)
    for p in found:
        print(p)
    print(f"{len(found)} problem(s) in {len(listing['tables'])} listed tables")
    return 1 if found else 0


if __name__ == "__main__":
    sys.exit(main())
