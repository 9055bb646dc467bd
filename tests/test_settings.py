"""Each alert setting has one home, its config field (:mod:`rlstm_utils.core.settings`): ``follow`` and every
role of ``nodes`` take its default, range and help from there, and refuse a bad value with the same line."""
import dataclasses

import nodefeed
import pytest

from rlstm_utils.cli import main
from rlstm_utils.core import settings
from rlstm_utils.core.errors import ConfigError
from rlstm_utils.nodes.seal import KEY_ENV
from rlstm_utils.surveillance import cli
from rlstm_utils.surveillance.conflicts import AlertConfig


def _parsed(argv):
    import argparse

    from rlstm_utils.cli import nodes
    p = argparse.ArgumentParser()
    sub = p.add_subparsers(dest="cmd")
    cli.add_parser(sub)
    nodes.add_parser(sub)
    return p.parse_args(argv)


@pytest.mark.parametrize("argv", [["follow", "--replay", "x"], ["nodes", "node", "--block", "0-0"],
                                  ["nodes", "local", "--replay", "x", "--alerts", "a"]])
def test_every_alert_option_takes_its_default_from_its_config_field(argv):
    args = vars(_parsed(argv))
    found = settings.options(AlertConfig)
    assert set(found) == {"min_h", "min_v", "p_alert", "p_clear", "pair_correlation"}
    for dest, field in found.items():
        assert args[dest] == field.default, dest
    assert settings.from_args(AlertConfig, args) == AlertConfig()


@pytest.mark.parametrize("option, value, message", [
    ("--pair-correlation", "5", "--pair-correlation must be a correlation >= 0 and < 1, not 5.0"),
    ("--pair-correlation", "nan", "--pair-correlation must be a correlation >= 0 and < 1, not nan"),
    ("--pair-correlation", "-3", "--pair-correlation must be a correlation >= 0 and < 1, not -3.0"),
    ("--p-clear", "0.5", "--p-clear 0.5 must be at most --p-alert 0.02"),
    ("--min-h", "0", "--min-h must be a number of metres > 0 and <= 100,000, not 0.0"),
])
@pytest.mark.parametrize("command", [["follow", "--replay", "missing.sbs"],
                                     ["nodes", "node", "--block", "0-0", "--origin=36,120"],
                                     ["nodes", "alerts", "--alerts", "-", "--origin=36,120"]])
def test_follow_and_nodes_refuse_a_bad_alert_setting_with_one_line(command, option, value, message, capsys,
                                                                   monkeypatch):
    monkeypatch.setenv(KEY_ENV, nodefeed.SEAL.hex())
    assert main([*command, option, value]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err and len(err.strip().splitlines()) == 1


def test_a_config_made_in_code_checks_itself():
    with pytest.raises(ConfigError, match="AlertConfig: p_alert must be a probability > 0 and <= 1, not 5"):
        AlertConfig(p_alert=5)
    with pytest.raises(ConfigError, match="AlertConfig: p_clear 0.1 must be at most p_alert 0.02"):
        AlertConfig(p_clear=0.1)
    assert dataclasses.replace(AlertConfig(), p_alert=0.5).p_alert == 0.5
