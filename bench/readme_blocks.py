"""The README's console blocks: parse, run, compare with what they show, and regenerate them.

A block is a fenced ``console`` block of README.md: ``$ `` lines are commands
(a command goes on while its single quotes are open or its line ends in
``\\``), the lines after one, up to the next, are what it shows. A block
preceded by ``<!-- readme: vehicle -->`` needs a vehicle on an MQTT broker
and is not run here; ``<!-- readme: slow -->`` marks one that takes minutes
(run with ``--slow``, or TRAILERPLAN_README_SLOW=1 in the test).

Every block runs in order in one scratch directory (``examples`` linked in),
with ``trailerplan`` on the PATH as this checkout's CLI, and ``127.0.0.1:8000``
standing for a server the caller started. What a command printed is compared
with what the block shows, by these rules:

* whitespace is free (a block may lay a JSON answer out on several lines);
* ``...`` and ``…`` stand for anything, as they read, and so does a note
  between two (``... 5 more ...``);
* a number must equal the printed one rounded to the decimals shown;
* masked, so that they match any value: 32-hex ids (``[0-9a-f]{32}``, a
  server's random ids), and numbers that are times (under a key containing
  ``time`` or ``elapsed``, inside ``timings_s``, before ``/s``, after ``ETA``, in a CSV
  column whose header contains ``time``).

``--write`` puts what the commands print now into the blocks in place: every
number at its shown precision, masked ones too, so a block keeps its shape and
its elisions. A block whose shape no longer matches is reported, not written.

Usage: ``python bench/readme_blocks.py [--write] [--slow] [README]`` (starts its
own server on a free port for the curl blocks).
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
PLACEHOLDER_URL = "127.0.0.1:8000"
_SEP = "@@readme-block-command-end@@"
_NUMBER = r"-?\d+(?:\.\d+)?(?:[eE][-+]?\d+)?"
_HEX_ID = r"[0-9a-f]{32}"
# An elision: "...", "…", or a note between two, such as "... 5 more ...".
_TOKEN = re.compile(rf"(\.\.\.(?: [\w ]+ \.\.\.)?|…)|({_HEX_ID})|({_NUMBER})|(\S)")
# A time: a number under a key containing "time" or "elapsed", in "timings_s", before "/s", after "ETA".
_TIME_BEFORE = re.compile(r'((time|elapsed)[a-z_]*"?\s*[:=]\s*$)|("timings_s"\s*:\s*\{[^}]*$)|(ETA\s*$)')
_TIME_AFTER = re.compile(r"^/s")


@dataclass(frozen=True, slots=True)
class Command:
    """One ``$`` command of a block and what the block shows after it."""

    text: str
    shown: str


@dataclass(frozen=True, slots=True)
class Block:
    """A console block: its first line's number in the README, its commands, and its tag."""

    line: int
    commands: tuple[Command, ...]
    tag: str  # "" or what its <!-- readme: TAG --> comment says
    start: int  # index of the first line inside the fence
    end: int  # index of the closing fence


def blocks(text: str) -> list[Block]:
    """Every console block of a README's text."""
    lines = text.split("\n")
    out = []
    i = 0
    while i < len(lines):
        if lines[i].strip() != "```console":
            i += 1
            continue
        j = i + 1
        while lines[j].strip() != "```":
            j += 1
        tag = ""
        k = i - 1
        while k >= 0 and not lines[k].strip():
            k -= 1
        found = re.match(r"<!--\s*readme:\s*(\w+)\s*-->", lines[k].strip()) if k >= 0 else None
        if found:
            tag = found.group(1)
        out.append(Block(i + 2, tuple(_commands(lines[i + 1 : j])), tag, i + 1, j))
        i = j + 1
    return out


def _commands(lines: list[str]) -> list[Command]:
    cmds: list[Command] = []
    k = 0
    while k < len(lines):
        if not lines[k].startswith("$ "):
            raise ValueError(f"a console block must begin with a '$ ' command, got {lines[k]!r}")
        text = lines[k][2:]
        k += 1
        while (text.count("'") % 2 or text.endswith("\\")) and k < len(lines):
            text += "\n" + lines[k]
            k += 1
        shown = []
        while k < len(lines) and not lines[k].startswith("$ "):
            shown.append(lines[k])
            k += 1
        cmds.append(Command(text, "\n".join(shown)))
    return cmds


@dataclass(frozen=True, slots=True)
class _Slot:
    """A number of a shown output: where it is, its decimals, and whether it is masked."""

    start: int
    end: int
    decimals: int
    masked: bool


def _time_column(shown: str, at: int) -> bool:
    """Whether position ``at`` lies in a CSV column whose header (the shown text's first line) says time."""
    header = shown.split("\n", 1)[0].split(",")
    start = shown.rfind("\n", 0, at) + 1
    end = shown.find("\n", at)
    line = shown[start : end if end >= 0 else len(shown)]
    if start == 0 or len(header) < 2 or line.count(",") != len(header) - 1:
        return False
    return "time" in header[shown[start:at].count(",")]


def _pattern(shown: str, greedy: bool = False) -> tuple[re.Pattern[str], list[_Slot]]:
    """A regex for what ``shown`` stands for, and its numbers' slots (one capture group each).

    Elisions match as little as they can, or, ``greedy``, as much.
    """
    parts, slots = [], []
    for m in _TOKEN.finditer(shown):
        wild, hexid, number, char = m.groups()
        if wild:
            parts.append(r"[\s\S]*" if greedy else r"[\s\S]*?")
        elif hexid:
            parts.append(_HEX_ID)
        elif number:
            before, after = shown[: m.start()], shown[m.end() :]
            masked = bool(
                _TIME_BEFORE.search(before) or _TIME_AFTER.match(after) or _time_column(shown, m.start())
            )
            decimals = len(number.split(".")[1].split("e")[0].split("E")[0]) if "." in number else 0
            slots.append(_Slot(m.start(), m.end(), decimals, masked))
            parts.append(f"({_NUMBER})")
        else:
            parts.append(re.escape(char))
    return re.compile(r"\s*" + r"\s*".join(parts) + r"\s*\Z"), slots


def compare(shown: str, printed: str) -> list[str]:
    """What differs between what a block shows and what its command printed (empty: they agree).

    An elision may stand for less or for more (the first of five trailers, or the
    first four): the output agrees if it agrees either way.
    """
    lazy = _compare(shown, printed, greedy=False)
    return lazy if not lazy else min(lazy, _compare(shown, printed, greedy=True), key=len)


def _compare(shown: str, printed: str, greedy: bool) -> list[str]:
    pattern, slots = _pattern(shown, greedy)
    m = pattern.match(printed)
    if m is None:
        cut = printed if len(printed) < 3000 else printed[:3000] + " [...]"
        return [f"the output no longer has the shown shape:\n--- shown\n{shown}\n--- printed\n{cut}"]
    problems = []
    for k, slot in enumerate(slots):
        if slot.masked:
            continue
        want = shown[slot.start : slot.end]
        got = m.group(k + 1)
        if round(float(got), slot.decimals) != round(float(want), slot.decimals):
            problems.append(
                f"shown {want}, printed {got} (near {shown[max(0, slot.start - 40) : slot.start]!r})"
            )
    return problems


def regenerate(shown: str, printed: str) -> str | None:
    """``shown`` with every number replaced by what was printed, at the shown precision (None: no match).

    Elisions are read the way that agrees best with what is shown (:func:`compare`).
    """
    greedy = bool(_compare(shown, printed, False)) and len(_compare(shown, printed, True)) < len(
        _compare(shown, printed, False)
    )
    pattern, slots = _pattern(shown, greedy)
    m = pattern.match(printed)
    if m is None:
        return None
    out, at = [], 0
    for k, slot in enumerate(slots):
        value = float(m.group(k + 1))
        new = f"{value:.{slot.decimals}f}" if slot.decimals else m.group(k + 1)
        out += [shown[at : slot.start], new]
        at = slot.end
    return "".join([*out, shown[at:]])


def workdir(base: Path) -> Path:
    """A scratch directory for the blocks: ``examples`` linked in, ``bin/trailerplan`` this checkout's CLI."""
    base.mkdir(parents=True, exist_ok=True)
    (base / "examples").symlink_to(ROOT / "examples")
    shim = base / ".bin" / "trailerplan"
    shim.parent.mkdir()
    shim.write_text(f'#!/bin/sh\nexec "{sys.executable}" -m trailerplan.cli "$@"\n')
    shim.chmod(0o755)
    return base


def run_block(block: Block, cwd: Path, url: str, timeout: float = 600) -> list[str]:
    """What each command of ``block`` prints (stdout and stderr together), run in one shell in order."""
    host = url.removeprefix("http://")
    script = []
    for cmd in block.commands:
        # Keep each command's exit status for the next (a block may show `echo $?`).
        script += [cmd.text.replace(PLACEHOLDER_URL, host), f"__s=$?; echo; echo {_SEP}; (exit $__s)"]
    env = {
        **os.environ,
        "PATH": f"{cwd / '.bin'}{os.pathsep}{os.environ.get('PATH', '')}",
        "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]).rstrip(os.pathsep),
    }
    proc = subprocess.run(
        ["bash", "-c", "\n".join(script)],
        cwd=cwd,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        timeout=timeout,
    )
    return [part.strip("\n") for part in proc.stdout.split(_SEP + "\n")][: len(block.commands)]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("readme", nargs="?", default=str(README))
    parser.add_argument("--write", action="store_true", help="put what the commands print into the blocks")
    parser.add_argument("--slow", action="store_true", help="also run the blocks marked slow")
    parser.add_argument(
        "--adopt",
        action="store_true",
        help="with --write: a block whose shape changed takes the output as printed",
    )
    args = parser.parse_args(argv)
    sys.path.insert(0, str(ROOT))
    from tests.service.server import Server

    path = Path(args.readme)
    text = path.read_text()
    lines = text.split("\n")
    drifted = 0
    edits: list[tuple[int, int, list[str]]] = []
    with tempfile.TemporaryDirectory() as tmp:
        cwd = workdir(Path(tmp) / "work")
        server: Server | None = None  # started for the first block that needs one
        try:
            for block in blocks(text):
                if block.tag in ("vehicle", "postgres") or (block.tag == "slow" and not args.slow):
                    print(f"line {block.line}: skipped ({block.tag})", file=sys.stderr)
                    continue
                if server is None and any(PLACEHOLDER_URL in c.text for c in block.commands):
                    server = Server(Path(tmp) / "server", workers=1).start()
                printed = run_block(block, cwd, server.url if server is not None else "")
                new_lines = []
                for cmd, out in zip(block.commands, printed, strict=True):
                    problems = compare(cmd.shown, out)
                    if problems:
                        drifted += 1
                        print(f"line {block.line}: $ {cmd.text.splitlines()[0]}", file=sys.stderr)
                        for p in problems:
                            print(f"  {p}", file=sys.stderr)
                    # A block whose shape changed is left for a person to edit.
                    fresh = regenerate(cmd.shown, out) if problems else cmd.shown
                    shown = (out if args.adopt else cmd.shown) if fresh is None else fresh
                    new_lines += [f"$ {cmd.text}", *([shown] if shown else [])]
                edits.append((block.start, block.end, "\n".join(new_lines).split("\n")))
        finally:
            if server is not None:
                server.stop()
    if args.write:
        for start, end, new in reversed(edits):  # from the last, so earlier indices hold
            lines[start:end] = new
        path.write_text("\n".join(lines))
    print(f"{drifted} command(s) drifted" + (" (written)" if args.write else ""), file=sys.stderr)
    return 1 if drifted and not args.write else 0


if __name__ == "__main__":
    sys.exit(main())
