"""Assemble README.md from docs/sections/*.md and the committed benchmark tables.

README.md keeps everything up to the line ``<!-- SECTIONS -->``; below it come the sections in
:data:`ORDER`, each with every line ``<!-- INCLUDE path -->`` replaced by that file's text (a
table written by a benchmark). Run it after a benchmark, so the README shows what was measured::

    python scripts/build_readme.py
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
MARK = "<!-- SECTIONS -->"
ORDER = (
    "cli.md",
    "scenes.md",
    "methods.md",
    "validation.md",
    "speed.md",
    "planning.md",
    "designs.md",
    "fidelity.md",
    "dependencies.md",
)
INCLUDE = re.compile(r"^<!-- INCLUDE (\S+) -->$", re.MULTILINE)


def expand(text: str) -> str:
    """``text`` with its include markers replaced by the files they name (relative to ROOT)."""

    def repl(m: re.Match[str]) -> str:
        path = ROOT / m.group(1)
        if not path.is_file():
            raise SystemExit(f"build_readme: {m.group(1)} (included) does not exist")
        return path.read_text().rstrip("\n")

    return INCLUDE.sub(repl, text)


def main() -> int:
    readme = ROOT / "README.md"
    head = readme.read_text().split(MARK)[0].rstrip("\n")
    parts = [head, "", MARK, ""]
    for name in ORDER:
        path = ROOT / "docs" / "sections" / name
        if not path.is_file():
            print(f"build_readme: skipping missing docs/sections/{name}", file=sys.stderr)
            continue
        parts += [expand(path.read_text()).rstrip("\n"), ""]
    tmp = readme.with_suffix(".md.tmp")
    tmp.write_text("\n".join(parts))
    tmp.replace(readme)
    print(f"wrote {readme}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
