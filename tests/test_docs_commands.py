"""Every ``show3d-kit`` command line in the README and docs parses as written, and
``show3d-kit --help`` shows each command's summary whole.

The lines come from fenced code blocks (backslash continuations joined, comments dropped,
pipelines and ``&&`` lists split) and from inline code spans. Each one is parsed against
the click commands with ``make_context`` (``resilient_parsing`` off, so a missing argument,
an unknown option or a bad choice fails), and nothing runs; files need not exist. Three
kinds of line:

- ``show3d-kit NAME`` alone names a command in prose: the command must exist;
- a usage synopsis (``[optional]``, ``a|b``, ``(A | B)``, ``...``): its required form (the
  first alternative, brackets dropped) must parse, and every option it names must exist;
- anything else is a command line and must parse whole.
"""

from __future__ import annotations

import re
import shlex
from pathlib import Path

import click
import pytest

from show3d_kit.cli.main import cli

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]
FENCE = re.compile(r"^```([^\n]*)\n(.*?)^```", re.MULTILINE | re.DOTALL)
CODE_SPAN = re.compile(r"`([^`\n]+(?:\n[^`\n]+)*)`")  # may wrap, not over a blank line
SHELL_LANGS = {"", "bash", "sh", "shell", "console"}
ENV_ASSIGNMENT = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*=")
SYNOPSIS_MARKS = re.compile(r"[\[\]()]|\.\.\.|\S\|\S")


def _segments(line: str) -> list[list[str]]:
    """The simple commands of one shell line: words, split at pipes and lists, no comments."""
    lexer = shlex.shlex(line, posix=True, punctuation_chars=";&|")
    lexer.whitespace_split = True
    lexer.commenters = "#"
    segments: list[list[str]] = [[]]
    for token in lexer:
        if token and set(token) <= set(";&|"):
            segments.append([])
        else:
            segments[-1].append(token)
    return [s for s in segments if s]


def _kit_args(words: list[str]) -> list[str] | None:
    """The arguments after ``show3d-kit`` (environment assignments before it skipped)."""
    while words and ENV_ASSIGNMENT.match(words[0]):
        words = words[1:]
    if words and Path(words[0]).name == "show3d-kit":
        return words[1:]
    return None


def command_lines(text: str) -> list[str]:
    """Every ``show3d-kit`` line of a Markdown text, as written (continuations joined)."""
    lines: list[str] = []
    for lang, body in FENCE.findall(text):
        if lang.strip().lower() not in SHELL_LANGS:
            continue
        for line in body.replace("\\\n", " ").splitlines():
            line = line.strip().removeprefix("$ ")
            if "show3d-kit" in line:
                lines += _split_shell(line)
    for span in CODE_SPAN.findall(FENCE.sub("", text)):
        span = " ".join(span.split())
        if re.match(r"^(\S+/)?show3d-kit(\s|$)", span):
            lines.append(span)
    return lines


def _split_shell(line: str) -> list[str]:
    """A code-block line's ``show3d-kit`` commands (a synopsis is kept whole)."""
    if SYNOPSIS_MARKS.search(line.split(" #")[0]):
        return [line.split(" #")[0].strip()] if re.match(r"^(\S+/)?show3d-kit\s", line) else []
    found = []
    for words in _segments(line):
        args = _kit_args(words)
        if args is not None:
            found.append(shlex.join(["show3d-kit", *args]))
    return found


def required_form(synopsis: str) -> str:
    """A synopsis with its optional parts dropped and the first of each alternative kept."""
    text = synopsis.replace("...", " ")
    previous = None
    while previous != text:  # innermost brackets first
        previous, text = text, re.sub(r"\[[^\[\]]*\]", " ", text)
    text = re.sub(r"\(\s*([^()|]*?)\s*\|[^()]*\)", r"\1", text)
    text = re.sub(r"(\S+?)\|\S+", r"\1", text)
    return " ".join(text.split())


def _parse_command(name: str, args: list[str], parent: click.Context) -> None:
    """``make_context`` of command ``name`` under ``parent``; a group's subcommand in turn."""
    group = parent.command
    assert isinstance(group, click.Group)
    command = group.get_command(parent, name)
    assert command is not None, f"no command {name!r}"
    if not isinstance(command, click.Group):
        command.make_context(name, args, parent=parent, resilient_parsing=False)
        return
    at = next((i for i, a in enumerate(args) if not a.startswith("-")), len(args))
    with click.Context(command, info_name=name, parent=parent, resilient_parsing=False) as ctx:
        if at:
            command.parse_args(ctx, list(args[:at]))
        if at < len(args):
            _parse_command(args[at], args[at + 1 :], ctx)


def _parse(args: list[str], placeholders: bool = False) -> None:
    """``make_context`` of the group and then of the command; --help exits early (fine).
    With ``placeholders`` (a synopsis), a value written as a metavariable (``N``, ``S``)
    may fail its type; a missing or unknown parameter still fails."""
    at = next((i for i, a in enumerate(args) if not a.startswith("-")), len(args))
    try:
        with click.Context(cli, info_name="show3d-kit", resilient_parsing=False) as ctx:
            if at:  # the group's own options (-v, -q, --help, --version)
                cli.parse_args(ctx, list(args[:at]))
            if at == len(args):
                return
            _parse_command(args[at], list(args[at + 1 :]), ctx)
    except click.exceptions.Exit as done:
        assert done.exit_code == 0
    except click.BadParameter as bad:
        value = str(bad).split("'")[1] if "'" in str(bad) else ""
        if isinstance(bad, click.MissingParameter) or not (
            placeholders and re.fullmatch(r"[A-Z][A-Z0-9_<>]*", value)
        ):
            raise


def _options_of(args: list[str]) -> set[str]:
    """The options of the command that ``args`` name (a group's subcommand if named)."""
    command: click.Command = cli
    for word in args:
        if isinstance(command, click.Group) and word in command.commands:
            command = command.commands[word]
        elif not word.startswith("-"):
            break
    assert command is not cli, f"no command in {args!r}"
    return {o for p in command.params for o in (*p.opts, *p.secondary_opts)} | {"-h", "--help"}


def check(line: str) -> None:
    """Raise (click's usage error, or an assertion) when ``line`` does not parse as written."""
    words = shlex.split(line)
    args = _kit_args(words)
    assert args is not None, line
    commands = cli.list_commands(click.Context(cli))
    names = [w for w in args if w in commands]
    if not args:  # the program itself, named in prose
        return
    if len(args) == 1 and not args[0].startswith("-"):
        assert args[0] in commands, f"no command {args[0]!r}"
        return
    if SYNOPSIS_MARKS.search(line):
        if names:
            unknown = set(re.findall(r"(?<![\w-])--?[a-zA-Z][\w-]*", line)) - _options_of(args)
            assert not unknown - {"-v", "-q", "-qq", "--verbose", "--quiet"}, unknown
        _parse(shlex.split(required_form(line))[1:], placeholders=True)
        return
    _parse(args)


@pytest.fixture
def no_file_checks(monkeypatch: pytest.MonkeyPatch) -> None:
    """The docs name files of a reader's machine: click checks types, not existence."""
    monkeypatch.setattr(click.Path, "convert", lambda self, value, param, ctx: Path(value))


ALL_LINES = [(p, line) for p in PAGES for line in command_lines(p.read_text(encoding="utf-8"))]


def test_the_extractor_finds_blocks_spans_and_synopses() -> None:
    text = (
        "Run `show3d-kit synth --out w` or `show3d-kit report`.\n\n```bash\n"
        "OMP_NUM_THREADS=1 show3d-kit split c.parquet \\\n  --out s  # a comment\n"
        "make x && .venv/bin/show3d-kit validate z.zip --manifest m | tee log\n```\n\n"
        "```\nshow3d-kit plan [--variant V] --scale smoke|full\n```\n\n```toml\nshow3d-kit = 1\n```\n"
    )
    assert command_lines(text) == [
        "show3d-kit split c.parquet --out s",
        "show3d-kit validate z.zip --manifest m",
        "show3d-kit plan [--variant V] --scale smoke|full",
        "show3d-kit synth --out w",
        "show3d-kit report",
    ]
    assert required_form(
        "show3d-kit f --base C (--object A | --all-objects) [--x [--y Y]] --k a|b"
    ) == ("show3d-kit f --base C --object A --k a")


def test_the_checker_refuses_what_would_not_run(no_file_checks: None) -> None:
    check("show3d-kit split clean.parquet --out split/")
    for wrong in (
        "show3d-kit split --by subject --holdout XYZ109,LYA722",  # no CLEAN, no --out
        "show3d-kit split c.parquet --out s --by subjects",  # not a choice
        "show3d-kit evaluate p.npz --labels l.jsonl --no-such-option",
        "show3d-kit evaluate P --labels L [--nonsense]",  # a synopsis naming no option
        "show3d-kit no-such-command",
    ):
        with pytest.raises((click.UsageError, AssertionError)):
            check(wrong)


@pytest.mark.parametrize(
    "page, line", ALL_LINES, ids=[f"{p.name}:{line[:60]}" for p, line in ALL_LINES]
)
def test_every_documented_command_line_parses(page: Path, line: str, no_file_checks: None) -> None:
    check(line)


def test_the_docs_hold_command_lines() -> None:
    assert len(ALL_LINES) > 60  # a broken extractor would find none


def test_help_shows_every_command_summary_whole() -> None:
    from click.testing import CliRunner

    out = CliRunner().invoke(cli, ["--help"], terminal_width=80).output
    names = cli.list_commands(click.Context(cli))
    rows = [line for line in out.splitlines() if re.match(r"^  (\S+)  ", line)]
    rows = [row for row in rows if row.split()[0] in names]
    assert len(rows) == len(names)
    assert [row for row in rows if row.rstrip().endswith("...")] == []
    groups = [cli]
    while groups:  # every command and subcommand: whole at any width, not only at 80 columns
        group = groups.pop()
        for name, command in group.commands.items():
            summary = command.get_short_help_str(limit=30)
            assert summary and not summary.endswith("..."), name
            if isinstance(command, click.Group):
                groups.append(command)
                sub = CliRunner().invoke(cli, [name, "--help"], terminal_width=80).output
                assert "..." not in sub.split("Commands:")[-1], name


def test_no_help_text_names_a_latex_label() -> None:
    from click.testing import CliRunner

    texts = [CliRunner().invoke(cli, ["--help"]).output]
    for name in cli.list_commands(click.Context(cli)):
        texts.append(CliRunner().invoke(cli, [name, "--help"]).output)
    found = [t for t in texts if re.search(r"\b(tab|eq|fig|sec):[a-z]", t)]
    assert found == []
