#!/usr/bin/env python3
"""Checks that the documentation cannot go stale.

1. Transcripts. Every ```console block in README.md and docs/**/*.md is a transcript: a line
   `$ COMMAND` (continued on the next line after a trailing backslash) is run, and the lines
   after it, up to the next `$ ` line or the end of the block, are the output it must print
   (stdout and stderr together, as a terminal shows them); a here-document (`<<'EOF'` …
   `EOF`) belongs to its command. In the expected output
   - `[..]` matches any text within one line (a timing, a path, a version),
   - a line `...` matches any number of lines, none included,
   - a first line `? N` says the command exits with status N (otherwise it must exit 0).
   The commands of one block run in order in one shell (`cd`, files and variables carry over)
   in a fresh scratch folder holding `scenarios/`, `examples/` and `crates/` of this checkout
   (read-only use), with the `robosync` under test first on PATH.

2. Command lines. Every `robosync …` line of a ```sh, ```bash or ```console block must name a
   real subcommand, and every `--flag` it uses must be one that subcommand's --help lists, so
   that a command shown without its output (it needs hardware, other machines or minutes of
   real time) still matches the program.

3. Links. Every relative link of README.md, ARCHITECTURE.md, python/README.md and
   docs/**/*.md must name a file of this checkout and, with a `#fragment`, a heading of it
   (GitHub's anchors).

4. The README, the front page, stays at most 250 lines long.

Usage: check-transcripts.py [--bin PATH] [--print] [FILE.md ...]
  --bin PATH  the robosync binary (default target/release/robosync)
  --print     print what each transcript's commands print instead of comparing (to write one)
Exit status 1 on any difference, with the file, line and a diff.
"""

import argparse
import difflib
import os
import re
import shlex
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

# Blocks that are not run, by (file, first command): each needs something CI does not have.
# A listed block that no longer exists is an error, so this list cannot go stale either.
NOT_RUN = {
    # none: commands that need a robot, a ROS 2 bridge or other machines are shown in ```sh
    # blocks, whose command lines are still checked against --help (part 2 above).
}

TIMEOUT_S = 180
README_MAX_LINES = 250
MARK = "\x1eROBOSYNC-TRANSCRIPT-RC="


def doc_files(args):
    if args:
        return [Path(a).resolve() for a in args]
    return [ROOT / "README.md"] + sorted((ROOT / "docs").rglob("*.md"))


def fenced_blocks(path):
    """(info string, first line number, lines) of every fenced block of a Markdown file."""
    blocks, cur, info, start, fence = [], None, "", 0, ""
    for n, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
        s = line.strip()
        if cur is None:
            m = re.match(r"^(`{3,}|~{3,})\s*([^`]*)$", s)
            if m:
                fence, info, start, cur = m.group(1), m.group(2).strip(), n + 1, []
        elif s.startswith(fence) and s.strip(fence[0]) == "":
            blocks.append((info, start, cur))
            cur = None
        else:
            cur.append(line)
    return blocks


def parse_transcript(start, lines):
    """[(line number, command, expected lines)] of a console block."""
    steps, i = [], 0
    while i < len(lines):
        if not lines[i].startswith("$ "):
            if lines[i].strip():
                raise ValueError(f"line {start + i}: output before the first `$ ` command")
            i += 1
            continue
        n, cmd = start + i, lines[i][2:]
        while cmd.endswith("\\") and i + 1 < len(lines):
            i += 1
            cmd += "\n" + lines[i]
        i += 1
        here = re.search(r"<<-?\s*'?([A-Za-z_]+)'?", cmd)
        if here:  # a here-document: its lines up to the terminator are part of the command
            while i < len(lines):
                cmd += "\n" + lines[i]
                i += 1
                if lines[i - 1].strip() == here.group(1):
                    break
        out = []
        while i < len(lines) and not lines[i].startswith("$ "):
            out.append(lines[i])
            i += 1
        steps.append((n, cmd, out))
    return steps


def line_matches(pattern, line):
    if "[..]" not in pattern:
        return pattern == line
    rx = ".*".join(re.escape(p) for p in pattern.split("[..]"))
    return re.fullmatch(rx, line, re.S) is not None


def lines_match(expected, actual):
    """Whether `actual` matches `expected` with `...` lines and `[..]` placeholders."""
    memo = {}

    def go(i, j):
        if (i, j) in memo:
            return memo[(i, j)]
        if i == len(expected):
            r = j == len(actual)
        elif expected[i].strip() == "...":
            r = go(i + 1, j) or (j < len(actual) and go(i, j + 1))
        else:
            r = j < len(actual) and line_matches(expected[i], actual[j]) and go(i + 1, j + 1)
        memo[(i, j)] = r
        return r

    sys.setrecursionlimit(max(10000, 4 * (len(expected) + len(actual)) + 100))
    return go(0, 0)


def tidy(lines):
    lines = [l.rstrip() for l in lines]
    while lines and not lines[-1]:
        lines.pop()
    return lines


def scratch_dir(bindir):
    d = Path(tempfile.mkdtemp(prefix="robosync-doc-"))
    for name in ("scenarios", "examples", "crates"):
        os.symlink(ROOT / name, d / name)
    return d


def run_block(steps, binary, bindir):
    """The output lines and exit status of every step, run in one shell in a scratch folder."""
    d = scratch_dir(bindir)
    script = []
    for _, cmd, _ in steps:
        script.append(cmd)
        # the marker keeps the command's status for the next one's `$?`
        script.append(f'__rc=$?; printf "\\n{MARK}%d\\n" $__rc; (exit $__rc)')
    env = dict(os.environ)
    env.update(
        PATH=f"{bindir}{os.pathsep}{env.get('PATH', '')}",
        NO_COLOR="1",
        TERM="dumb",
        COLUMNS="100",
        LC_ALL="C.UTF-8",
    )
    env.pop("CARGO_TERM_COLOR", None)
    try:
        p = subprocess.run(
            ["bash", "--noprofile", "--norc", "-c", "\n".join(script) + "\nwait\n"],
            cwd=d,
            env=env,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            timeout=TIMEOUT_S * max(1, len(steps)),
        )
        text = p.stdout.decode("utf-8", errors="replace")
    finally:
        shutil.rmtree(d, ignore_errors=True)
    results, cur = [], []
    for line in text.split("\n"):
        if line.startswith(MARK):
            # the marker's printf begins with a newline: drop the empty line it adds
            if cur and cur[-1] == "":
                cur.pop()
            results.append((cur, int(line[len(MARK):])))
            cur = []
        else:
            cur.append(line)
    while len(results) < len(steps):
        results.append((cur, -1))
        cur = []
    return results


def help_text(binary, path, cache):
    key = tuple(path)
    if key not in cache:
        p = subprocess.run([binary, *path, "--help"], capture_output=True, text=True)
        cache[key] = p.stdout if p.returncode == 0 else None
    return cache[key]


def subcommands(help_):
    cmds, on = set(), False
    for line in help_.splitlines():
        if line.startswith("Commands:"):
            on = True
            continue
        if on:
            if not line.startswith("  "):
                break
            cmds.add(line.split()[0])
    return cmds


def command_lines(info, start, lines):
    """(line number, words) of every `robosync` command line of a shell-like block."""
    out, i = [], 0
    while i < len(lines):
        n, line = start + i, lines[i]
        while line.rstrip().endswith("\\") and i + 1 < len(lines):
            i += 1
            line = line.rstrip()[:-1] + " " + lines[i]
        i += 1
        here = re.search(r"<<-?\s*'?([A-Za-z_]+)'?", line)
        if here:  # skip a here-document's lines
            while i < len(lines) and lines[i].strip() != here.group(1):
                i += 1
            i += 1
        s = line.strip()
        if info == "console":
            if not s.startswith("$ "):
                continue
            s = s[2:]
        for part in re.split(r"\s(?:&&|\|\||;|\|)\s", s):
            part = part.strip().lstrip("(")
            if not part.startswith("robosync ") and part != "robosync":
                continue
            try:
                words = shlex.split(part, comments=True)
            except ValueError:
                words = part.split()
            words = [w for w in words if not re.match(r"^\d*[<>]", w)]
            out.append((n, words[1:]))
    return out


def check_command(binary, words, cache):
    """An error message, or None when the subcommand exists and knows every flag."""
    path = []
    top = help_text(binary, [], cache)
    for w in words:
        if w.startswith("-"):
            break
        h = help_text(binary, path, cache)
        if h is None or w not in subcommands(h):
            break
        path.append(w)
    if not path and words and not words[0].startswith("-"):
        return f"no robosync subcommand in `robosync {' '.join(words)}`"
    h = help_text(binary, path, cache)
    if h is None:
        return f"`robosync {' '.join(path)} --help` failed"
    for w in words[len(path):]:
        m = re.match(r"^(--[A-Za-z0-9][A-Za-z0-9-]*)(=.*)?$", w)
        if m:
            flag = m.group(1)
            if flag in ("--help", "--version"):
                continue
            if not re.search(re.escape(flag) + r"(?![A-Za-z0-9-])", h + top):
                return f"`robosync {' '.join(path)}` has no option {flag}"
    return None


def slug(heading):
    """GitHub's anchor of a heading."""
    h = re.sub(r"[`*_]|\[|\]\([^)]*\)", "", heading.strip().lower())
    h = "".join(c for c in h if c.isalnum() or c in " -_")
    return h.replace(" ", "-")


def anchors(path, cache={}):
    if path not in cache:
        found, fence = set(), False
        for line in path.read_text(encoding="utf-8").splitlines():
            if re.match(r"^\s*(```|~~~)", line):
                fence = not fence
            elif not fence and re.match(r"^#{1,6} ", line):
                base, n = slug(line.lstrip("#")), 0
                while (base if n == 0 else f"{base}-{n}") in found:
                    n += 1
                found.add(base if n == 0 else f"{base}-{n}")
        cache[path] = found
    return cache[path]


def check_links(files):
    errors = []
    for f in files:
        text, fence = [], False
        for line in f.read_text(encoding="utf-8").splitlines():
            if re.match(r"^\s*(```|~~~)", line):
                fence = not fence
                text.append("")
            else:
                text.append("" if fence else re.sub(r"`[^`]*`", "", line))
        for n, line in enumerate(text, 1):
            for target in re.findall(r"\]\(([^)\s]+)\)", line):
                if re.match(r"^[a-z]+:", target):
                    continue
                file_part, _, frag = target.partition("#")
                dest = (f.parent / file_part).resolve() if file_part else f
                rel = f.relative_to(ROOT).as_posix() if f.is_relative_to(ROOT) else str(f)
                if not dest.exists():
                    errors.append(f"{rel}:{n}: link to a missing file: {target}")
                elif frag and dest.suffix == ".md" and frag not in anchors(dest):
                    errors.append(f"{rel}:{n}: link to a missing heading: {target}")
    return errors


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--bin", default=str(ROOT / "target" / "release" / "robosync"))
    ap.add_argument("--print", action="store_true", dest="print_")
    ap.add_argument("files", nargs="*")
    a = ap.parse_args()
    binary = str(Path(a.bin).resolve())
    if not os.access(binary, os.X_OK):
        sys.exit(f"no robosync binary at {binary}: build it (cargo build --release) or pass --bin")
    bindir = Path(tempfile.mkdtemp(prefix="robosync-bin-"))
    os.symlink(binary, bindir / "robosync")

    failures, blocks_run, commands_run, lines_checked = [], 0, 0, 0
    not_run_seen, cache = set(), {}
    try:
        for f in doc_files(a.files):
            rel = f.relative_to(ROOT).as_posix() if f.is_relative_to(ROOT) else str(f)
            for info, start, lines in fenced_blocks(f):
                lang = info.split()[0] if info else ""
                if lang in ("sh", "bash", "console", "shell"):
                    for n, words in command_lines(lang, start, lines):
                        err = check_command(binary, words, cache)
                        lines_checked += 1
                        if err:
                            failures.append(f"{rel}:{n}: {err}")
                if lang != "console":
                    continue
                try:
                    steps = parse_transcript(start, lines)
                except ValueError as e:
                    failures.append(f"{rel}: {e}")
                    continue
                if not steps:
                    continue
                key = (rel, steps[0][1].split("\n")[0])
                if key in NOT_RUN:
                    not_run_seen.add(key)
                    print(f"not run: {rel}:{steps[0][0]}: {NOT_RUN[key]}")
                    continue
                results = run_block(steps, binary, bindir)
                blocks_run += 1
                for (n, cmd, expected), (actual, rc) in zip(steps, results):
                    commands_run += 1
                    actual = tidy(actual)
                    want_rc = 0
                    exp = list(expected)
                    if exp and re.fullmatch(r"\? -?\d+", exp[0].strip()):
                        want_rc = int(exp.pop(0).strip()[2:])
                    exp = tidy(exp)
                    if a.print_:
                        print(f"--- {rel}:{n}: $ {cmd}  (exit {rc})")
                        print("\n".join(actual))
                        continue
                    problems = []
                    if rc != want_rc:
                        problems.append(f"exit status {rc}, expected {want_rc}")
                    if not lines_match(exp, actual):
                        # show a placeholder line that matches its actual line as that line
                        shown = [
                            actual[k] if k < len(actual) and "[..]" in e and line_matches(e, actual[k])
                            else e
                            for k, e in enumerate(exp)
                        ]
                        diff = difflib.unified_diff(shown, actual, "expected", "actual", lineterm="")
                        problems.append("output differs:\n" + "\n".join(diff))
                    if problems:
                        failures.append(f"{rel}:{n}: $ {cmd}\n  " + "\n  ".join(problems))
    finally:
        shutil.rmtree(bindir, ignore_errors=True)
    readme_lines = len((ROOT / "README.md").read_text(encoding="utf-8").splitlines())
    if readme_lines > README_MAX_LINES:
        failures.append(f"README.md has {readme_lines} lines, more than {README_MAX_LINES}: "
                        "it is the front page; move the details into docs/")
    link_files = [ROOT / "README.md", ROOT / "ARCHITECTURE.md", ROOT / "python" / "README.md"]
    link_files += sorted((ROOT / "docs").rglob("*.md"))
    link_errors = check_links(link_files if not a.files else doc_files(a.files))
    failures += link_errors
    for key in NOT_RUN:
        if key not in not_run_seen:
            failures.append(f"NOT_RUN lists a block that no longer exists: {key}")
    for msg in failures:
        print(f"FAIL {msg}\n")
    print(
        f"transcripts: {commands_run} commands in {blocks_run} blocks run and compared; "
        f"{lines_checked} robosync command lines checked against --help; links of "
        f"{len(link_files)} files checked; {len(failures)} differences"
    )
    sys.exit(1 if failures else 0)


if __name__ == "__main__":
    main()
