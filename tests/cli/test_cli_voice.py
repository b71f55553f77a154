"""One CLI voice: defaults and choices from the config, each command's own --set
example, one meaning per option name, warnings that say so."""

from __future__ import annotations

import re
import typing
import warnings

import click
import pytest

from nidtools.cli.common import setup_logging
from nidtools.cli.main import nid
from nidtools.config import EvaluateConfig, field_info, resolve_config
from tests.helpers.cli import run_nid

COMMANDS = sorted(nid.commands)
SECTION = {"preprocess": "preprocess", "slam": "slam", "extract-mesh": "mesh", "evaluate":
           "evaluate", "synth": "synth", "demo": None, "info": None, "summarize": None}  # fmt: skip


def _help(capsys, command: str) -> str:
    code, out, err = run_nid(capsys, command, "--help")
    assert code == 0, err
    return re.sub(r"\s+", " ", out)


@pytest.mark.parametrize("command", COMMANDS)
def test_defaults_are_shown_one_way(capsys, command):
    text = re.sub(r"nidtools\[\w+\]", "", _help(capsys, command))  # pip extras
    # click's own brackets only: [default: ...], [required], ranges like [x>=0].
    for bracket in re.findall(r"\[([^\]]*)\]", text):
        ok = (
            bracket.startswith("default: ")
            or bracket == "required"
            or re.match(r"x?[<>]=", bracket)
        )
        ok = ok or re.fullmatch(r"[A-Z_|.\- ]+", bracket)  # usage: [OPTIONS], [OUT_DIR]
        ok = ok or re.fullmatch(r"[\w\-]+(\|[\w\-]+)+", bracket)  # choices: [se3|sim3]
        assert ok, f"nid {command} --help: [{bracket}] is not click's default form"


@pytest.mark.parametrize("command", [c for c in COMMANDS if SECTION.get(c)])
def test_each_set_example_is_a_real_key_of_its_own_section(capsys, command):
    m = re.search(r"e\.g\. --set (\S+)=(\S+?);", _help(capsys, command))
    assert m, command
    key, value = m.groups()
    assert key.split(".")[0] == SECTION[command]
    resolve_config(overrides=[f"{key}={value}"])  # raises on an unknown key


def test_choices_and_defaults_come_from_the_config(capsys):
    cmd = nid.commands["evaluate"]
    align = next(p for p in cmd.params if p.name == "align")
    assert tuple(align.type.choices) == typing.get_args(
        typing.get_type_hints(EvaluateConfig)["align"]
    )
    text = _help(capsys, "evaluate")
    assert f"Timestamp tolerance, s. [default: {EvaluateConfig().max_diff_s}]" in text
    # Presets that change a default say so, read from the presets themselves.
    synth = _help(capsys, "synth")
    frames = field_info("synth.frames")[1]
    assert f"[default: {frames}; synth-loop preset: 600, synth-rotation preset: 200]" in synth
    assert "[default: yolo; replica preset: none]" in _help(capsys, "preprocess")


def test_demo_help_names_its_folder(capsys):
    assert "OUT_DIR defaults to ./nid-demo" in _help(capsys, "demo")


def test_frames_is_a_count_and_the_frames_file_has_its_own_name(capsys):
    for command in ("synth", "demo"):
        opt = next(p for p in nid.commands[command].params if p.name == "frames")
        assert isinstance(opt.type, click.types.IntParamType)
    text = _help(capsys, "evaluate")
    assert "--frames-file" in text and "--frames " not in text.replace("--frames-file", "")


def test_library_warnings_are_one_warning_line(capsys):
    import logging

    logging.captureWarnings(False)  # pytest swapped warnings.showwarning since an earlier call
    setup_logging(quiet=True)
    with warnings.catch_warnings():
        warnings.simplefilter("always")
        warnings.warn("something odd", UserWarning, stacklevel=1)
    err = capsys.readouterr().err
    assert err == "warning: UserWarning: something odd\n"
    logging.captureWarnings(False)
