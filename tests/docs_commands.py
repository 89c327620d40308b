#!/usr/bin/env python3
"""Every command and file the documentation names exists.

    python3 tests/docs_commands.py [--bin-dir target/release]

Reads README.md, ARCHITECTURE.md, CONTRIBUTING.md and docs/*.md. For each
command line of exo-synth, exo-lab or exo-run (in a shell block or inline
code), it runs `BIN [SUBCOMMAND] --help` and checks that the subcommand exists
and that every `--flag` the line uses is in that help. For `scripts/*.sh`,
`--example NAME` and `--bench NAME` it checks the file exists, and so for
every repository path in inline code (`runtime/src/bus/drive.rs`). Exits 1
naming each command or path that does not exist, with its file and line.
"""
import glob
import os
import re
import shlex
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BINS = ("exo-synth", "exo-lab", "exo-run")
# Binaries with subcommands; exo-run takes the artifact as its first argument.
WITH_SUBCOMMANDS = {"exo-synth", "exo-lab"}
PATH_RE = re.compile(r"^[A-Za-z0-9_.*-]+(/[A-Za-z0-9_.*-]*)+$")
KNOWN_ROOTS = ("runtime", "synth", "sim", "lab", "tests", "firmware", "fuzz", "schemas", "scripts", "gains", "docs", ".ci")


def documents():
    names = ["README.md", "ARCHITECTURE.md", "CONTRIBUTING.md"] + sorted(glob.glob("docs/*.md", root_dir=ROOT))
    return [n for n in names if os.path.exists(os.path.join(ROOT, n))]


def snippets(text):
    """(line number, text) of every shell-block line and every inline code span."""
    in_block = False
    for i, line in enumerate(text.split("\n"), 1):
        if line.strip().startswith("```"):
            in_block = not in_block
            continue
        if in_block:
            yield i, line.split("  #")[0].split(" # ")[0]
        else:
            for m in re.finditer(r"`([^`]+)`", line):
                yield i, m.group(1)


class Helps:
    def __init__(self, bin_dir):
        self.bin_dir = bin_dir
        self.cache = {}

    def text(self, binary, sub):
        key = (binary, sub)
        if key not in self.cache:
            args = [os.path.join(self.bin_dir, binary)] + ([sub] if sub else []) + ["--help"]
            r = subprocess.run(args, capture_output=True, text=True)
            self.cache[key] = r.stdout + r.stderr if r.returncode == 0 else None
        return self.cache[key]


def check_command(words, helps):
    """What is wrong with one command line (empty when nothing)."""
    binary = os.path.basename(words[0])
    rest = words[1:]
    problems = []
    sub = None
    if binary in WITH_SUBCOMMANDS:
        subs = [w for w in rest if not w.startswith("-")]
        if not subs:
            return problems
        sub = subs[0].split("|")[0]
        if not re.fullmatch(r"[a-z][a-z-]*", sub):
            return problems  # a placeholder such as ARTIFACT
    help_text = helps.text(binary, sub)
    if help_text is None:
        return [f"`{binary} {sub or ''} --help` fails: no such command"]
    for w in rest:
        for flag in re.findall(r"--[a-z][a-z0-9-]*", w):
            if flag not in help_text:
                problems.append(f"`{binary}{' ' + sub if sub else ''}` has no option {flag}")
    return problems


def check_path(p):
    p = p.rstrip(".,:;)")
    if any(c in p for c in "<>{}$ ") or p.startswith(("target/", "../", "/", "~")):
        return None
    if p.split("/")[0] not in KNOWN_ROOTS:
        return None
    full = os.path.join(ROOT, p)
    if glob.glob(full) or os.path.exists(full):
        return None
    return f"no file or folder {p}"


def main():
    bin_dir = os.path.join(ROOT, "target", "release")
    if "--bin-dir" in sys.argv:
        bin_dir = sys.argv[sys.argv.index("--bin-dir") + 1]
    for b in BINS:
        if not os.path.exists(os.path.join(bin_dir, b)):
            sys.exit(f"docs_commands: {bin_dir}/{b} is missing: build exo-synth, exo-lab and exo-run (--features socketcan) first")
    helps = Helps(bin_dir)
    failures, commands, paths = [], 0, 0
    for doc in documents():
        text = open(os.path.join(ROOT, doc), encoding="utf-8").read()
        for line_no, snippet in snippets(text):
            where = f"{doc}:{line_no}"
            try:
                words = shlex.split(snippet)
            except ValueError:
                words = snippet.split()
            # Commands may follow `&&`, `cd … &&`, an environment assignment or a path.
            for start, w in enumerate(words):
                base = os.path.basename(w)
                if base in BINS and (start == 0 or words[start - 1] in ("&&", ";", "|") or "=" in words[start - 1]):
                    end = next((k for k in range(start + 1, len(words)) if words[k] in ("&&", ";", "|", ">", "2>")), len(words))
                    commands += 1
                    failures += [f"{where}: {p}" for p in check_command(words[start:end], helps)]
            # cargo's own --example / --bench (exo-lab has a --bench flag of its own).
            for k, w in enumerate(words):
                if w in ("--example", "--bench") and k + 1 < len(words) and "cargo" in words[:k]:
                    name = words[k + 1]
                    kind = "examples" if w == "--example" else "benches"
                    if not glob.glob(os.path.join(ROOT, "*", kind, name + ".rs")) and not glob.glob(os.path.join(ROOT, "*", kind, name, "main.rs")):
                        failures.append(f"{where}: no {w[2:]} named {name}")
            if len(words) == 1 and PATH_RE.match(words[0]):
                paths += 1
                problem = check_path(words[0])
                if problem:
                    failures.append(f"{where}: {problem}")
            for w in words:
                if w.startswith("scripts/") or w.startswith("tests/") and w.endswith((".sh", ".py")):
                    problem = check_path(w)
                    if problem:
                        failures.append(f"{where}: {problem}")
    for f in failures:
        print(f"docs_commands: {f}")
    print(f"docs_commands: {commands} commands and {paths} paths in {len(documents())} documents checked, {len(failures)} do not exist")
    sys.exit(1 if failures else 0)


if __name__ == "__main__":
    main()
