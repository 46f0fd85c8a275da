"""Every command in the README and docs/ is run, here or by a named test or script.

Each fenced block in the pages says by its info string how it is checked:

- ``sh``: run here, each page's blocks in order in one bash (``set -euo pipefail``, so
  a failing command fails the page), against a real ``slam-service`` on a free port of
  127.0.0.1: the pages' ``localhost:8000`` and ``127.0.0.1:8000`` become its address,
  and every other port they name (8001, 8010, 5433, ...) a free one of its own;
  ``SLAM_URL`` is its address, for a ``slam-drive`` given no ``--url``; ``.venv/bin/`` is the
  bin directory of the Python running the tests (in CI, that very ``.venv``), whose ``pip``
  is kept off the network (``PIP_NO_INDEX``: ``pip install evo`` must find it installed, as
  the test extra does); ``HOME`` is a directory of the page's own (evo writes its settings
  there). The pages run side by side, each with its own service and directory.
- ``console``: its ``$ `` lines are run the same way; the lines below each are what it
  prints, ``…`` standing for anything, and must appear in the output in that order
  (so a printed figure that goes stale fails here).
- ``python``: run with this interpreter, in the same order (its ports localised alike).
- ``sh-by FILE``: every line stands verbatim in FILE, which runs it (``.ci/run``, a test).
- ``sh-like FILE``: FILE, a test or a script ``.ci/run`` runs, does what the block does
  (the container, which needs an image build, minutes, and an engine; GTSAM's files).
- ``sh-bench``: benchmark command lines; each script is asked for ``--help`` and must
  accept every flag the line gives (a whole run takes minutes to half an hour).
- ``sh-by-hand``: the README's command that serves; it must be the test command's set-up
  (which ``.ci/run`` runs) with the tests' packages left out, then ``slam-service``.
- ``text``: output or data, not a command.
"""

from __future__ import annotations

import os
import re
import shlex
import signal
import socket
import subprocess
import sys
from collections.abc import Iterator
from contextlib import suppress
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from typing import TYPE_CHECKING
from urllib.parse import urlsplit

import pytest

from tests.conftest import AppFactory

if TYPE_CHECKING:
    from tests.conftest import ServiceFactory

ROOT = Path(__file__).resolve().parents[1]
# Every page a reader is sent to: a page added to docs/ (or data/) is checked without being listed here.
PAGES = sorted(str(page.relative_to(ROOT)) for page in [ROOT / "README.md", *ROOT.glob("docs/*.md"),
                                                         *ROOT.glob("data/**/*.md")])
RUN = {"sh", "console", "python"}
KINDS = RUN | {"sh-by", "sh-like", "sh-bench", "sh-by-hand", "text"}
FENCE = re.compile(r"^```([^\n]*)\n(.*?)^```[ \t]*$", re.M | re.S)
PORT = re.compile(r"(?<![\d.])(80\d\d|5433)(?!\d)")  # the ports the pages name
VENV = re.compile(r"(?<![\w/.])\.venv/bin/")  # the README's venv: the one running the tests
MARK = "@@docs-output@@"


@dataclass(frozen=True)
class Block:
    page: str
    line: int
    kind: str
    arg: str
    text: str

    def __str__(self) -> str:
        return f"{self.page}:{self.line}"


def blocks(page: str) -> list[Block]:
    source = (ROOT / page).read_text()
    found = []
    for match in FENCE.finditer(source):
        kind, _, arg = match.group(1).strip().partition(" ")
        found.append(Block(page, source.count("\n", 0, match.start()) + 1, kind, arg.strip(), match.group(2)))
    return found


ALL = [b for page in PAGES for b in blocks(page)]


def commands(text: str) -> list[str]:
    """The block's command lines, a trailing backslash joining a line to the next."""
    return [line for line in text.replace("\\\n", " ").splitlines() if line.strip()]


def of_kind(kind: str, page: str | None = None) -> list[Block]:
    return [b for b in ALL if b.kind == kind and (page is None or b.page == page)]


def test_every_block_says_how_it_is_checked() -> None:
    assert len(ALL) > 20 and {"README.md", "docs/client.md", "docs/export.md"} <= set(PAGES)
    unknown = [f"{b} ```{b.kind}" for b in ALL if b.kind not in KINDS]
    assert unknown == [], f"blocks whose info string is none of {sorted(KINDS)}"
    ci = (ROOT / ".ci" / "run").read_text()
    for b in ALL:
        if b.kind in ("sh-by", "sh-like"):
            assert (ROOT / b.arg).is_file(), f"{b}: {b.arg} is no file"
        if b.kind == "sh-like":
            assert b.arg.startswith("tests/") or b.arg in ci, f"{b}: neither pytest nor .ci/run runs {b.arg}"


@pytest.mark.parametrize("block", of_kind("sh-by"), ids=str)
def test_sh_by_blocks_stand_verbatim_in_the_file_that_runs_them(block: Block) -> None:
    runner = (ROOT / block.arg).read_text()
    for line in commands(block.text):
        assert line in runner, f"{block}: {block.arg} does not run {line!r}"


def readme_commands() -> tuple[str, str]:
    (serve,) = of_kind("sh-by-hand", "README.md")
    (test,) = [b for b in of_kind("sh-by", "README.md") if "pytest" in b.text]
    return serve.text.strip(), test.text.strip()


def test_the_readme_test_command_is_the_first_pytest_line_and_ci_runs_it_verbatim() -> None:
    _, test = readme_commands()
    inside = [line for b in blocks("README.md") for line in b.text.splitlines() if "pytest" in line]
    assert inside[0] == test  # what a reader, and a check of the set-up, take for it
    assert test in (ROOT / ".ci" / "run").read_text()


def test_the_readme_is_a_page_not_a_manual() -> None:
    assert len((ROOT / "README.md").read_text().splitlines()) <= 300


def test_the_readme_s_api_table_gives_every_point_setting_the_default_post_sessions_fills_in(app: AppFactory) -> None:
    """Issue 22: the table made ``world_size`` and the noises look required, though ``POST /sessions {}`` works."""
    (row,) = [line for line in (ROOT / "README.md").read_text().splitlines() if line.startswith("| `POST /sessions`")]
    assert "`{}`" in row
    point = row.split("(point: ", 1)[1].split("; se2:", 1)[0]
    named = dict(re.findall(r'`"(\w+)"` ([\d.]+|`"\w+"`|the world\'s centre)', point))
    answer = app().client().post("/sessions", json={})
    assert answer.status_code == 201
    session = answer.json()
    assert set(named) == set(session) - {"id", "name", "created_at", "model", "counts"}  # every setting, no other
    for key, default in named.items():
        if default == "the world's centre":
            assert session[key] == [session["world_size"] / 2] * 2
        elif default.startswith("`"):
            assert session[key] == default.strip('`"'), key
        else:
            assert session[key] == float(default), key


def packages(command: str) -> set[str]:
    install = re.search(r"apt-get install -y ([^&]+)", command)
    assert install, command
    return set(install.group(1).split())


def test_the_readme_serve_command_is_the_test_set_up_without_the_tests() -> None:
    serve, test = readme_commands()
    assert packages(serve) <= packages(test)
    assert packages(test) - packages(serve) == {"chromium", "postgresql"}  # the tests' own
    venv = "python3 -m venv .venv && .venv/bin/pip install -e "
    assert serve.endswith(f"{venv}. && .venv/bin/slam-service --db slam.db")
    assert f"{venv}'.[test]' && .venv/bin/python -m pytest -q" in test


@pytest.mark.parametrize("line", [line for b in of_kind("sh-bench") for line in commands(b.text)])
def test_benchmark_command_lines_are_ones_the_scripts_accept(line: str) -> None:
    argv = shlex.split(line)
    if argv[:3] == [".venv/bin/pip", "install", "-e"]:
        extra = re.fullmatch(r"\.\[(\w+)\]", argv[3])
        assert extra and f"\n{extra.group(1)} = [" in (ROOT / "pyproject.toml").read_text()
        return
    assert argv[0] == ".venv/bin/python" and argv[1].startswith("benchmarks/"), line
    shown = usage(argv[1])
    for flag in (a for a in argv[2:] if a.startswith("--")):
        assert re.search(rf"{re.escape(flag)}\b", shown), f"{argv[1]} takes no {flag}"


@cache
def usage(benchmark: str) -> str:
    """What ``benchmark --help`` prints (once a script: each imports its peers)."""
    shown = subprocess.run([sys.executable, str(ROOT / benchmark), "--help"], capture_output=True, text=True,
                           timeout=120, cwd=ROOT, check=False)
    assert shown.returncode == 0, shown.stderr
    return shown.stdout


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def script(page_blocks: list[Block], port: int, python_dir: Path) -> str:
    """One bash script for a page's runnable blocks; console commands' output between markers."""
    ports = {"8000": str(port)}
    bin_dir = f"{Path(sys.executable).parent}/"

    def localised(text: str) -> str:
        text = VENV.sub(bin_dir, text)
        return PORT.sub(lambda m: ports.setdefault(m.group(1), str(free_port())), text)

    parts = ["set -euo pipefail"]
    for n, b in enumerate(page_blocks):
        if b.kind == "sh":
            parts.append(localised(b.text))
        elif b.kind == "python":
            path = python_dir / f"block-{n}.py"
            path.write_text(localised(b.text))
            parts.append(f'"{sys.executable}" {shlex.quote(str(path))}')
        else:
            for line in b.text.splitlines():
                if line.startswith("$ "):
                    parts.append(f"echo {MARK}; {{ {localised(line[2:])} ; }} 2>&1 || true")
    parts.append(f"echo {MARK}")
    return "\n".join(parts) + "\n"


def expected(page_blocks: list[Block]) -> list[tuple[str, list[str]]]:
    """(command, the lines it must print, in order) for every console command."""
    runs: list[tuple[str, list[str]]] = []
    for b in page_blocks:
        if b.kind != "console":
            continue
        for line in b.text.splitlines():
            if line.startswith("$ "):
                runs.append((f"{b}: {line[2:]}", []))
            elif line.strip() and line.strip() != "…":
                runs[-1][1].append(line)
    return runs


def printed_in_order(wanted: list[str], output: list[str]) -> str | None:
    """None if every wanted line (``…`` for anything) matches an output line, in order; else the first that does
    not."""
    rest = iter(output)
    for line in wanted:
        pattern = re.compile(".*".join(re.escape(part) for part in line.split("…")))
        if not any(pattern.fullmatch(out.rstrip()) for out in rest):
            return line
    return None


RUNNABLE = [page for page in PAGES if any(b.kind in RUN for b in blocks(page))]


@dataclass
class PageRun:
    """A page's commands, running in a bash of their own against a service of their own."""

    page: str
    process: subprocess.Popen[str] | None  # None: not run here (see ``skipped``)
    skipped: str = ""

    def result(self) -> tuple[int, str]:
        assert self.process
        output, _ = self.process.communicate(timeout=300)
        return self.process.returncode, output


def start(page: str, service: ServiceFactory, where: Path) -> PageRun:
    if page == "docs/deployment.md" and os.geteuid() != 0 and not os.environ.get("CI"):
        return PageRun(page, None, "its PostgreSQL is started as the postgres user, which needs root")
    svc = service()
    port = urlsplit(svc.url).port
    assert port
    work = where / "work"
    work.mkdir(parents=True)
    (work / "data").symlink_to(ROOT / "data")  # the pages run from the repository's root
    (where / "home").mkdir()  # evo writes its settings under HOME
    env = {**os.environ, "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}",
           "HOME": str(where / "home"), "PIP_NO_INDEX": "1"}  # a page's pip install finds what the tests have
    env = {k: v for k, v in env.items() if not k.startswith("SLAM_")} | {"SLAM_URL": svc.url}  # slam-drive's default
    page_blocks = [b for b in blocks(page) if b.kind in RUN]
    process = subprocess.Popen(["bash", "-c", script(page_blocks, port, where)], cwd=work, env=env, text=True,
                               stdout=subprocess.PIPE, stderr=subprocess.STDOUT, start_new_session=True)
    return PageRun(page, process)


@pytest.fixture(scope="module")
def page_runs(module_service: ServiceFactory, tmp_path_factory: pytest.TempPathFactory) -> Iterator[dict[str, PageRun]]:
    """Every page's commands, started at once: most of their time is a client waiting on a service, so the
    pages run side by side in about the time of the longest (the README's Victoria Park) rather than the sum."""
    runs = {page: start(page, module_service, tmp_path_factory.mktemp("page")) for page in RUNNABLE}
    yield runs
    for run in runs.values():
        if run.process:
            with suppress(ProcessLookupError):  # what a page started in the background and left (a failure midway)
                os.killpg(run.process.pid, signal.SIGKILL)
            run.process.wait()


# one worker runs every page (pytest-xdist): the fixture starts them all, and each test waits for its own
@pytest.mark.xdist_group("docs-pages")
@pytest.mark.parametrize("page", RUNNABLE)
def test_the_page_s_commands_run_and_print_what_it_says(page: str, page_runs: dict[str, PageRun]) -> None:
    run = page_runs[page]
    if run.skipped:
        pytest.skip(run.skipped)
    code, output = run.result()
    assert code == 0, f"{page}'s commands failed:\n{output[-3000:]}"
    outputs = output.split(MARK + "\n")[1:-1]
    runs = expected([b for b in blocks(page) if b.kind in RUN])
    assert len(outputs) == len(runs)
    for (command, wanted), printed in zip(runs, outputs, strict=True):
        missing = printed_in_order(wanted, printed.splitlines())
        assert missing is None, f"{command}\ndid not print {missing!r}; it printed:\n{printed}"
