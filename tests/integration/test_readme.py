"""The README as a front door: its Python example runs as written and prints what it says, it
stays short, its links and the docs' links resolve, and it cites nothing a reader cannot look up.

The example is run in a fresh process (it sets up the runtime itself, as the README shows: x64,
the command line's XLA flags, the compilation cache, here the test session's private one). It
compiles the closed loop twice and its reverse pass once, about a minute on 2 cores, so it is
marked slow (``.ci/run`` runs it after the README's test command); the static checks, including
that every ``jm.NAME`` the example uses exists, run in the README's test command.
"""

from __future__ import annotations

import ast
import os
import pathlib
import re
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]
README = ROOT / "README.md"
DOCS = sorted((ROOT / "docs").glob("*.md"))
MAX_LINES = 300
#: XLA options that only shorten compilation (LLVM's optimisation passes), for the slow run
FAST_COMPILE = "--xla_backend_optimization_level=0 --xla_llvm_disable_expensive_passes=true"


def _blocks(text: str) -> list[tuple[str, str]]:
    """The fenced code blocks of a Markdown text as (language, body), in order."""
    return [(m[1], m[2]) for m in re.finditer(r"^```(\w*)\n(.*?)^```$", text, re.M | re.S)]


def _examples() -> list[tuple[str, str | None]]:
    """Each ```python block of the README with the ```text block right after it (its stated
    output) or None."""
    blocks = _blocks(README.read_text(encoding="utf-8"))
    out = []
    for i, (lang, body) in enumerate(blocks):
        if lang == "python":
            nxt = blocks[i + 1] if i + 1 < len(blocks) else None
            out.append((body, nxt[1] if nxt is not None and nxt[0] == "text" else None))
    return out


def _slug(heading: str) -> str:
    """GitHub's anchor of a Markdown heading: lower case, punctuation dropped, spaces -> '-'."""
    return re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")


def _anchors(path: pathlib.Path) -> set[str]:
    text = re.sub(r"^```.*?^```$", "", path.read_text(encoding="utf-8"), flags=re.M | re.S)
    seen: dict[str, int] = {}
    anchors = set()
    for m in re.finditer(r"^#{1,6} (.+)$", text, re.M):
        s = _slug(m[1])
        anchors.add(s if s not in seen else f"{s}-{seen[s]}")
        seen[s] = seen.get(s, 0) + 1
    return anchors


def _links(path: pathlib.Path) -> list[str]:
    text = re.sub(r"^```.*?^```$", "", path.read_text(encoding="utf-8"), flags=re.M | re.S)
    return re.findall(r"\]\(([^)\s]+)\)", text)


def test_readme_is_at_most_300_lines():
    n = len(README.read_text(encoding="utf-8").splitlines())
    assert n <= MAX_LINES, f"README.md has {n} lines; the front door stays at most {MAX_LINES}"


def test_readme_has_a_python_example_with_its_output():
    examples = _examples()
    assert examples, "README.md has no ```python example"
    assert all(out is not None for _, out in examples), "each example needs its ```text output"


@pytest.mark.parametrize("path", [README, *DOCS], ids=lambda p: p.relative_to(ROOT).as_posix())
def test_relative_links_point_to_existing_files(path):
    bad = []
    for link in _links(path):
        if re.match(r"[a-z]+:", link):  # http:, https:, mailto:
            continue
        target, _, anchor = link.partition("#")
        file = (path.parent / target).resolve() if target else path
        if not file.exists():
            bad.append(f"{link}: no file {file}")
        elif anchor and file.suffix == ".md" and anchor not in _anchors(file):
            bad.append(f"{link}: no heading #{anchor} in {file.name}")
    assert not bad, f"{path.name}: " + "; ".join(bad)


def test_docs_pages_exist():
    names = {p.name for p in DOCS}
    for page in ("calibration.md", "fidelity.md", "speed.md", "formats.md", "cli.md", "api.md"):
        assert page in names


def test_readme_cites_no_issue_or_round_numbers():
    text = README.read_text(encoding="utf-8")
    found = re.findall(r"\b(?:issue|round)s?\s+#?\d+", text, re.I)
    assert not found, f"README.md cites {found}: a reader of the repository cannot look these up"


def test_readme_example_uses_public_names_only():
    """Every ``jm.NAME`` and ``jaxmon.runtime.NAME`` the example uses exists (no JAX run)."""
    import jaxmon.runtime

    for code, _ in _examples():
        tree = ast.parse(code)
        for node in ast.walk(tree):
            if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name):
                if node.value.id == "jm":
                    assert node.attr in jaxmon.__all__, f"jm.{node.attr} is not public"
            if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Attribute)
                    and isinstance(node.value.value, ast.Name) and node.value.value.id == "jaxmon"
                    and node.value.attr == "runtime"):
                assert hasattr(jaxmon.runtime, node.attr), f"jaxmon.runtime.{node.attr}"


@pytest.mark.slow
@pytest.mark.parametrize("index", range(len(_examples())))
def test_readme_example_runs_and_prints_what_it_says(index, tmp_path):
    code, expected = _examples()[index]
    script = tmp_path / "example.py"
    script.write_text(code, encoding="utf-8")
    env = dict(os.environ)
    env["XLA_FLAGS"] = (env.get("XLA_FLAGS", "") + " " + FAST_COMPILE).strip()
    proc = subprocess.run(
        [sys.executable, str(script)], cwd=tmp_path, env=env, capture_output=True, text=True,
        timeout=900,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert proc.stdout.strip().splitlines() == expected.strip().splitlines()
