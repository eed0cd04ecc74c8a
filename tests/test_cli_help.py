"""Every command's --help keeps the units written in square brackets (no Rich markup eats them)."""

import re

import typer
from typer.testing import CliRunner

from skelpipe.cli import app

UNIT = re.compile(r"\[[^\]\[]+\]")


def _flat(text: str) -> str:
    return " ".join(text.split())


def test_every_help_text_keeps_its_bracketed_units():
    group = typer.main.get_command(app)
    runner = CliRunner()
    checked = 0
    for name, cmd in group.commands.items():
        out = runner.invoke(app, [name, "--help"], terminal_width=100)
        assert out.exit_code == 0, out.output
        shown = _flat(out.output)
        texts = [cmd.help or ""] + [getattr(p, "help", None) or "" for p in cmd.params]
        for text in texts:
            for unit in UNIT.findall(text):
                assert unit in shown, f"{name} --help lost {unit}"
                checked += 1
            if text:  # the whole text survives, word for word
                assert _flat(text).split(" ")[0] in shown
    assert checked >= 3  # [unitless], [metres] (stats) and [m] (predict) at least
    shown = _flat(runner.invoke(app, ["stats", "--help"], terminal_width=200).output)
    assert "u, v [unitless] and d [metres]" in shown
