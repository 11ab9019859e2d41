"""The CLI's help teaches (descriptions, choices, benchmark names), its flags parse to what the runtime takes, and
its log lines have one format whose level ``-v``/``-q`` set."""

from __future__ import annotations

import argparse
import logging

import pytest

from app.bench import available
from app.cli import build_parser, main
from app.log import LOGGER_NAME, configure
from app.observations import Observations
from core.scene import Ordering


def _subparsers(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    (action,) = (a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return dict(action.choices)


def test_every_subcommand_has_a_summary_and_a_longer_description() -> None:
    for name, sub in _subparsers(build_parser()).items():
        summary, _, rest = (sub.description or "").partition("\n\n")
        assert summary and rest.strip(), name


@pytest.mark.parametrize("command", ["headless", "console"])
def test_help_of_observations_and_ordering_names_every_choice(command: str) -> None:
    text = _subparsers(build_parser())[command].format_help()
    assert "vision" in text and "simulated" in text
    if command == "headless":
        flat = " ".join(text.split())
        assert all(o.value in flat for o in Ordering) and "'p<|v'" in flat


def test_bench_help_names_every_benchmark() -> None:
    text = " ".join(_subparsers(build_parser())["bench"].format_help().split())
    assert available() and all(name in text for name in available())


@pytest.mark.parametrize(("given", "source"), [("vision", Observations.VISION), ("simulated", Observations.SIMULATED),
                                              ("ideal", Observations.SIMULATED)])
def test_observations_parse_to_one_source(given: str, source: Observations) -> None:
    args = build_parser().parse_args(["headless", "--observations", given])
    assert args.observations is source


@pytest.mark.parametrize(("text", "ordering"), [("p<|v", Ordering.PRECISION_SUBJECT_TO_VISIBILITY),
                                                ("v", Ordering.VISIBILITY_ONLY),
                                                ("precision_only", Ordering.PRECISION_ONLY)])
def test_ordering_takes_names_and_short_forms(text: str, ordering: Ordering) -> None:
    assert build_parser().parse_args(["headless", "--ordering", text]).ordering is ordering


def test_a_bad_ordering_is_one_line_listing_the_choices(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exit_:
        build_parser().parse_args(["headless", "--ordering", "sideways"])
    err = capsys.readouterr().err
    assert exit_.value.code == 2 and err.count("\n") == 1 and all(o.value in err for o in Ordering)


def test_version_prints_the_program_and_a_version(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exit_:
        main(["--version"])
    words = capsys.readouterr().out.split()
    assert exit_.value.code == 0 and words[0] == "viewpoint" and len(words) == 2


@pytest.mark.parametrize(("flags", "level"), [([], logging.WARNING), (["-v"], logging.INFO),
                                              (["-vv"], logging.DEBUG), (["-q"], logging.ERROR),
                                              (["-v", "-q"], logging.WARNING)])
def test_verbose_and_quiet_set_the_level(flags: list[str], level: int, tmp_path) -> None:
    scene = tmp_path / "missing.toml"
    assert main([*flags, "check-scene", str(scene)]) == 2
    assert logging.getLogger(LOGGER_NAME).level == level


def test_a_user_error_is_one_log_line_in_the_shared_format(capsys: pytest.CaptureFixture[str], tmp_path) -> None:
    scene = tmp_path / "missing.toml"
    assert main(["check-scene", str(scene)]) == 2
    assert capsys.readouterr().err == f"viewpoint: error: {scene}: file not found\n"


def test_quiet_twice_hides_user_errors_but_keeps_the_status(capsys: pytest.CaptureFixture[str], tmp_path) -> None:
    assert main(["-qq", "check-scene", str(tmp_path / "missing.toml")]) == 2
    assert capsys.readouterr().err == ""


def test_log_lines_escape_control_characters(capsys: pytest.CaptureFixture[str], tmp_path) -> None:
    """A file name with a newline cannot forge a second log line."""
    scene = tmp_path / "a\nviewpoint: info: forged.toml"
    assert main(["check-scene", str(scene)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "\\x0a" in err


def test_configuring_twice_keeps_one_handler_and_writes_to_the_current_stderr(
    capsys: pytest.CaptureFixture[str],
) -> None:
    logger = configure(0)
    configure(1)
    assert len(logger.handlers) == 1
    logging.getLogger(f"{LOGGER_NAME}.runtime").info("loop %s started", "control")
    assert capsys.readouterr().err == "viewpoint.runtime: info: loop control started\n"
    configure(0)
