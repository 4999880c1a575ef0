"""The documentation site (``docs/``, ``mkdocs.yml``): it builds with ``--strict``, and every
python and bash block of its pages runs, so the pages cannot drift from the code.

A page's runnable blocks run in order in one temporary directory holding a copy of the
repository's ``cli.py`` (and ``examples/``), each block as its own process: python blocks
with this interpreter, bash blocks with ``bash -euo pipefail``. A block the tests cannot run
(your own robot's I/O, a cross-compiler) stands inside a ``!!! sketch "Sketch: ..."``
admonition, which the site shows as such; ``test_every_block_is_run_or_marked`` checks that
no other python or shell block is left out. A ``text`` block titled ``"Output (checked)"``
right after a runnable block lists lines that the block's output must contain; a ``toml``
block titled with a file name (``title="rover.toml"``) is written to that file first.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
RUN = {"python", "bash"}  # executed
QUIET = {"text", "toml", "c", "json", "cmake", "make"}  # shown, not executed (no commands)
FENCE = re.compile(r"^(?P<ind> *)```(?P<lang>[\w+-]*)(?P<info>[^`]*)$")
SKETCH = re.compile(r'^ *(!!!|\?\?\?\+?) sketch "Sketch: [^"]+"$')
CHECKED = 'title="Output (checked)"'
FILE = re.compile(r'^title="(?P<name>[\w.-]+\.toml)"$')


@dataclass(frozen=True)
class Block:
    page: str
    line: int  # 1-based line of the opening fence
    lang: str
    info: str
    code: str
    sketch: bool

    @property
    def where(self) -> str:
        return f"docs/{self.page}:{self.line}"


def _in_sketch(lines: list[str], i: int, indent: int) -> bool:
    """Whether the fence at line i (indented by ``indent``) is the body of a sketch
    admonition: the closest line above it with a smaller indentation opens one."""
    for j in range(i - 1, -1, -1):
        text = lines[j]
        if text.strip() and len(text) - len(text.lstrip(" ")) < indent:
            return bool(SKETCH.match(text))
    return False


def blocks(page: Path) -> list[Block]:
    """The fenced code blocks of one Markdown page, in order."""
    lines = page.read_text().splitlines()
    out, i = [], 0
    while i < len(lines):
        m = FENCE.match(lines[i])
        if not m:
            i += 1
            continue
        ind = len(m["ind"])
        j = i + 1
        while j < len(lines) and lines[j].strip() != "```":
            j += 1
        assert j < len(lines), f"{page}:{i + 1}: unclosed code block"
        code = "\n".join(x[ind:] for x in lines[i + 1:j]) + "\n"
        out.append(Block(str(page.relative_to(DOCS)), i + 1, m["lang"], m["info"].strip(),
                         code, ind > 0 and _in_sketch(lines, i, ind)))
        i = j + 1
    return out


PAGES = sorted(p for p in DOCS.rglob("*.md"))
ALL = [b for p in PAGES for b in blocks(p)]
RUNNABLE_PAGES = sorted({b.page for b in ALL if b.lang in RUN and not b.sketch})


def test_every_block_is_run_or_marked():
    """Every block declares a language; python and bash blocks run unless they are in a
    sketch admonition; other shells (console, sh, pycon) are not used, and a text block
    holds no command line, so nothing that looks runnable escapes the tests."""
    assert len(ALL) > 40 and len(RUNNABLE_PAGES) >= 9
    bad = []
    for b in ALL:
        if b.lang not in RUN | QUIET:
            bad.append(f"{b.where}: language {b.lang or '(none)'!r}: use python or bash "
                       "(runs), or text, toml, c, json")
        elif b.lang == "text" and not b.sketch and re.search(r"^(\$ |>>> )", b.code, re.M):
            bad.append(f"{b.where}: a text block with a command line: make it a bash or "
                       "python block, or mark it as a sketch")
        elif CHECKED in b.info and b.lang != "text":
            bad.append(f"{b.where}: only a text block can be checked output")
    assert not bad, "\n".join(bad)


def test_sketches_are_visible():
    """A sketch admonition is titled "Sketch: ...", so the reader sees that it is not run,
    and it holds at least one code block."""
    for page in PAGES:
        lines = page.read_text().splitlines()
        for i, text in enumerate(lines):
            if re.match(r"^ *(!!!|\?\?\?\+?) sketch\b", text):
                assert SKETCH.match(text), f"{page}:{i + 1}: title it \"Sketch: ...\""
                body = lines[i + 1:i + 4]
                assert any(x.strip().startswith("```") for x in body), f"{page}:{i + 1}"
    assert sum(b.sketch for b in ALL) >= 2


def _workdir(tmp_path: Path, unicycle: Path | None = None) -> Path:
    """A fresh working directory with ``cli.py`` and ``examples/``; with ``unicycle`` (a
    generated package) also a copy of it in ``generated/``, which the commands reuse as a
    fresh package (same spec hash and build record) instead of generating it again."""
    work = tmp_path / "work"
    work.mkdir()
    shutil.copy(ROOT / "cli.py", work / "cli.py")
    (work / "examples").symlink_to(ROOT / "examples")
    if unicycle is not None:
        shutil.copytree(unicycle, work / "generated" / "unicycle")
    return work


def run_block(b: Block, work: Path, n: int) -> str:
    """Run one block in ``work``; its output (stdout and stderr), or a failure naming the
    page, line and output."""
    if b.lang == "python":
        path = work / f".block{n}.py"
        cmd = [sys.executable, path.name]
    else:
        path = work / f".block{n}.sh"
        cmd = ["bash", "-euo", "pipefail", path.name]
    path.write_text(b.code)
    env = {**os.environ, "MPLBACKEND": "Agg", "PATH": f"{Path(sys.executable).parent}:"
           + os.environ.get("PATH", "")}
    res = subprocess.run(cmd, cwd=work, capture_output=True, text=True, timeout=1200,
                         env=env, stdin=subprocess.DEVNULL)
    out = res.stdout + res.stderr
    assert res.returncode == 0, f"{b.where} exited {res.returncode}:\n{b.code}\n{out[-4000:]}"
    return out


@pytest.mark.slow  # each page generates, compiles and simulates what it shows
@pytest.mark.parametrize("page", RUNNABLE_PAGES)
def test_page_blocks_run(page, tmp_path, shared_package):
    work = _workdir(tmp_path, shared_package("unicycle"))
    page_blocks = [b for b in ALL if b.page == page]
    last = None
    for n, b in enumerate(page_blocks):
        if b.lang in RUN and not b.sketch:
            last = (b, run_block(b, work, n))
        elif b.lang == "toml" and FILE.match(b.info):
            (work / FILE.match(b.info)["name"]).write_text(b.code)
        elif CHECKED in b.info:
            assert last is not None, f"{b.where}: checked output with no block before it"
            for line in filter(None, (x.strip() for x in b.code.splitlines())):
                assert line in last[1], f"{b.where}: {line!r} not in the output of " \
                                        f"{last[0].where}:\n{last[1][-3000:]}"


def test_mkdocs_build_strict(tmp_path):
    """``mkdocs build --strict`` (what ``pip install ".[docs]"`` enables): no broken link,
    no page outside the nav, no docstring the API pages cannot render."""
    res = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "-q",
                          "-d", str(tmp_path / "site")], cwd=ROOT, capture_output=True,
                         text=True, timeout=600, env={**os.environ, "NO_MKDOCS_2_WARNING": "1"})
    assert res.returncode == 0, res.stdout + res.stderr
    cli = (tmp_path / "site" / "reference" / "cli" / "index.html").read_text()
    for verb in ("models", "generate", "verify", "show", "simulate", "sweep"):
        assert f'id="{verb}"' in cli, verb
    assert "--scheduler" in cli and "cli-reference" not in cli
    api = (tmp_path / "site" / "reference" / "python-api" / "index.html").read_text()
    assert 'id="codegen.pipeline.generate"' in api and 'id="codegen.pipeline.GenerateConfig"' in api


def test_metadata_page_names_every_key():
    """The metadata.json reference lists exactly the keys of a generated package's
    metadata.json (the committed unicycle package)."""
    page = (DOCS / "reference" / "metadata.md").read_text()
    listed = re.findall(r"^\| `(\w+)` \|", page, re.M)
    meta = json.loads((ROOT / "generated" / "unicycle" / "metadata.json").read_text())
    assert len(listed) == len(set(listed))
    assert set(listed) == set(meta), (sorted(set(meta) - set(listed)),
                                      sorted(set(listed) - set(meta)))


def test_generated_package_page_names_real_keys():
    """Every metadata key the generated package's page names (its ``unicycle.metadata``
    line and each ``metadata["KEY"]``) is a key of the golden package's metadata.json."""
    page = (DOCS / "reference" / "generated-package.md").read_text()
    meta = json.loads((ROOT / "generated" / "unicycle" / "metadata.json").read_text())
    m = re.search(r"unicycle\.metadata\)?\s+# keys: (.*?)\.\.\.", page, re.S)
    assert m, "the page's unicycle.metadata line is gone"
    named = {k.strip() for k in re.sub(r"\s*#\s*", " ", m.group(1)).split(",") if k.strip()}
    named |= set(re.findall(r'metadata\["(\w+)"\]', page))
    assert len(named) >= 9
    assert named <= set(meta), sorted(named - set(meta))


def _bash_lines(text: str) -> list[str]:
    return re.findall(r"```bash\n(.*?)\n```", text, re.S)


def test_readme_is_short_and_its_commands_are_ci_s():
    """The README is at most 250 lines; its two commands are Getting started's, and its test
    command is the one .ci/run runs."""
    readme = (ROOT / "README.md").read_text()
    assert len(readme.splitlines()) <= 250
    main, tests = _bash_lines(readme)[:2]
    start = [b.code.strip() for b in blocks(DOCS / "getting-started.md") if b.lang == "bash"]
    assert start[:2] == [main, tests]
    ci = (ROOT / ".ci" / "run").read_text()
    ci_cmd = next(x for x in ci.splitlines() if x.startswith("pip install"))
    ci_cmd = ci_cmd.replace("pip install -q ", "pip install ")
    assert tests.endswith(ci_cmd), (tests, ci_cmd)
    assert '".[docs' in ci_cmd or ",docs" in ci_cmd  # the build test needs the docs extra
    assert main.endswith("python cli.py simulate unicycle --plot figures")


def test_readme_example_is_the_tested_one():
    """The README's example is the site's first example, which test_page_blocks_run runs."""
    readme = re.findall(r"```python\n(.*?)```", (ROOT / "README.md").read_text(), re.S)
    home = [b.code for b in blocks(DOCS / "index.md") if b.lang == "python"]
    assert len(readme) == 1 and readme[0] == home[0]
    assert 15 <= len(readme[0].splitlines()) <= 22
