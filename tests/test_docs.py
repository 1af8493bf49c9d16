"""The documentation: tables in step with the committed benchmarks, a strict MkDocs build, the
README's quick start and Python example as CI runs them."""

from __future__ import annotations

import importlib.util
import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def _script(name: str):
    path = ROOT / "scripts" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(name, path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _docs_tables():
    return _script("docs_tables")


def test_the_speed_goals_table_is_the_committed_benchmarks():
    # bench/goals.md is what scripts/speed_goals.py makes of the committed outputs
    want = _script("speed_goals").goals()
    assert (ROOT / "bench" / "goals.md").read_text() == want, (
        "bench/goals.md is out of date; run `python scripts/speed_goals.py`"
    )


def test_docs_tables_match_the_committed_benchmarks():
    stale = _docs_tables().stale_pages()
    assert not stale, (
        f"out of date with bench/: {[str(p.relative_to(ROOT)) for p in stale]}; "
        "run `python scripts/docs_tables.py`"
    )


def test_docs_tables_detects_and_repairs_a_stale_block(tmp_path):
    dt = _docs_tables()
    (tmp_path / "bench").mkdir()
    (tmp_path / "docs").mkdir()
    (tmp_path / "bench" / "t.md").write_text("| a |\n|---|\n| 2 |\n")
    page = tmp_path / "docs" / "p.md"
    page.write_text("x\n<!-- table:bench/t.md -->\n| a |\n|---|\n| 1 |\n<!-- end -->\ny\n")
    assert dt.stale_pages(tmp_path) == [page]
    page.write_text(dt.update(page.read_text(), tmp_path))
    assert dt.stale_pages(tmp_path) == []
    assert "| 2 |" in page.read_text() and "| 1 |" not in page.read_text()
    assert page.read_text().startswith("x\n") and page.read_text().endswith("<!-- end -->\ny\n")


def test_docs_tables_refuses_a_source_that_is_not_committed(tmp_path):
    dt = _docs_tables()
    with pytest.raises(FileNotFoundError, match=r"bench/missing\.md"):
        dt.update("<!-- table:bench/missing.md -->\n<!-- end -->\n", tmp_path)


def test_every_docs_page_is_in_the_site_navigation():
    nav = (ROOT / "mkdocs.yml").read_text()
    pages = sorted(p.name for p in (ROOT / "docs").glob("*.md"))
    assert pages and all(f": {name}" in nav for name in pages)


def test_mkdocs_builds_strictly(tmp_path):
    """Every link, anchor and docstring of the site resolves (``mkdocs build --strict``)."""
    if importlib.util.find_spec("mkdocs") is None:
        pytest.skip("mkdocs is not installed (pip install -e '.[test]')")
    if importlib.util.find_spec("mkdocstrings") is None:
        pytest.skip("mkdocstrings is not installed (pip install -e '.[test]')")
    # not --quiet: it hides the warnings from strict mode too, which then passes a dead link
    run = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "-d", str(tmp_path)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert run.returncode == 0, run.stderr[-3000:]
    assert "WARNING" not in run.stderr, run.stderr[-3000:]
    assert (tmp_path / "api" / "index.html").is_file()


def _readme_block(lang: str) -> list[str]:
    text = (ROOT / "README.md").read_text()
    return re.findall(rf"```{lang}\n(.*?)```", text, re.DOTALL)


def test_readme_is_short_and_its_quick_start_is_what_ci_runs():
    readme = (ROOT / "README.md").read_text()
    assert len(readme.splitlines()) <= 200
    (quick,) = [b for b in _readme_block("bash") if "pip install" in b]
    install, tests = quick.strip().splitlines()
    ci = (ROOT / ".ci" / "run").read_text()
    assert install.startswith('pip install -e ".[test]" && magchain solve problems/')
    assert 'pip install --quiet -e ".[test]"' in ci
    assert tests == "python -m pytest"
    assert re.search(r"^\S*python -m pytest$", ci, re.MULTILINE)
    scene = install.split("magchain solve ")[1].split()[0]
    assert (ROOT / scene).is_file()


def test_readme_python_example_runs(tmp_path, monkeypatch):
    """The README's example, run as a user would from the repository root (here a copy of its
    layout in a temporary directory, so the files it writes go there)."""
    import matplotlib.pyplot as plt

    (code,) = _readme_block("python")
    (tmp_path / "problems").symlink_to(ROOT / "problems")
    monkeypatch.chdir(tmp_path)
    namespace: dict = {}
    exec(compile(code, "README.md", "exec"), namespace)
    plt.close("all")
    for path in tmp_path.glob("*.json"):  # what the example writes is the command's JSON
        assert json.loads(path.read_text())["steps"]


def test_repository_names_no_file_outside_it():
    """Docs, code and scenes stand on their own: no reference to specification files that ship
    outside the repository (users do not have them)."""
    names = ["CONTRACT" + ".md", "PHYSICS" + ".md", "STYLE" + ".md", "../" + "shared"]
    files = subprocess.run(
        ["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=False
    ).stdout.split()
    if not files:
        pytest.skip("not a git checkout: no list of tracked files")
    found = []
    for name in files:
        path = ROOT / name
        if path.is_symlink() or not path.is_file() or path.suffix in {".png", ".gif", ".npz"}:
            continue
        text = path.read_text(encoding="utf-8", errors="replace")
        found += [f"{name}: {n}" for n in names if n in text]
    assert not found, found
