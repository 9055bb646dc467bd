"""Each alert setting has one home, its config field (:mod:`rlstm_utils.core.settings`): ``follow`` and every
role of ``nodes`` take its default, range and help from there, and refuse a bad value with the same line."""
import dataclasses

import nodefeed
import pytest

from rlstm_utils.cli import follow, main
from rlstm_utils.core import settings
from rlstm_utils.core.errors import ConfigError
from rlstm_utils.nodes.seal import KEY_ENV
from rlstm_utils.surveillance.conflicts import AlertConfig


def _parsed(argv):
    import argparse

    from rlstm_utils.cli import nodes
    p = argparse.ArgumentParser()
    sub = p.add_subparsers(dest="cmd")
    follow.add_parser(sub)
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


def _actions(argv_prefix):
    """Every option of the parser that ``argv_prefix`` names (``["follow"]``, ``["nodes", "router"]``)."""
    import argparse

    from rlstm_utils import cli

    p = cli.parser()
    for word in argv_prefix:
        p = next(a for a in p._actions if isinstance(a, argparse._SubParsersAction)).choices[word]
    return {a.option_strings[0]: a for a in p._actions if a.option_strings and a.dest != "help"}


NOT_SETTINGS = {"--learned"}                       # which predictor object to build, not a value of a config
NODES_OWN = {"--broker", "--token", "--user", "--password", "--tls-ca", "--key-file", "--block", "--nodes", "--check",
             "--status", "--alerts", "--replay"}      # where a member connects, who it is, what it reads and writes


@pytest.mark.parametrize("command", [["follow"], ["nodes", "router"], ["nodes", "node"], ["nodes", "alerts"],
                                     ["nodes", "local"]])
def test_every_option_takes_its_default_and_range_from_its_config_field(command):
    """follow's every option, and every option nodes shares with it, is a config field's: the same default, and a
    value out of the field's range is refused in the field's words."""
    from rlstm_utils.cli import follow as follow_cli
    from rlstm_utils.nodes.layout import LayoutConfig
    from rlstm_utils.nodes.node import NodeConfig
    from rlstm_utils.nodes.router import RouterConfig
    from rlstm_utils.screen import ScreenConfig

    configs = (*follow_cli._configs(), ScreenConfig, LayoutConfig, RouterConfig, NodeConfig)
    fields = {f.metadata["option"]: f for cls in configs for f in dataclasses.fields(cls) if f.metadata.get("option")}
    own = NOT_SETTINGS | (NODES_OWN if command[0] == "nodes" else set())
    missing = [o for o in _actions(command) if o not in fields and o not in own]
    assert not missing, f"{command}: options with no config field: {missing}"
    for option, action in _actions(command).items():
        if option in fields and option not in own:
            f = fields[option]
            assert action.default == f.default or (action.const is True and f.default is False), option
            assert action.help == f.metadata["help"], option


def test_a_setting_out_of_range_is_refused_in_code_and_on_the_command_line_alike(capsys):
    from rlstm_utils.surveillance.service import ServiceConfig
    from rlstm_utils.surveillance.setup import follow_config
    from rlstm_utils.surveillance.tracks import TrackConfig

    with pytest.raises(ConfigError, match="TrackConfig: grid_m must be a number of metres from 10 to 1,000,000"):
        TrackConfig(grid_m=1.0)
    with pytest.raises(ConfigError, match="ServiceConfig: status_every_s must be a number of seconds >= 0"):
        ServiceConfig(status_every_s=-1.0)
    with pytest.raises(ConfigError, match="FollowConfig: level must be a number >= 0 and < 1"):
        follow_config(level=1.5)
    with pytest.raises(TypeError, match="no follow setting named grid"):
        follow_config(grid=4000.0)
    assert main(["follow", "--replay", "missing.sbs", "--grid-m", "1"]) == 2
    assert "--grid-m must be a number of metres from 10 to 1,000,000, not 1.0" in capsys.readouterr().err


def test_no_module_below_the_command_line_builds_or_parses_a_command_line():
    """Library code builds configs: outside cli/ no module calls parse_args (a module's own ``main`` for
    ``python -m`` aside), takes an ``args`` namespace, or writes an option into a list of arguments. The report's
    builder starts its worker processes and kernels with command lines: a process boundary, not a setting."""
    import ast

    from rlstm_utils.core import paths

    found = []
    for path in sorted((paths.PROJECT_ROOT / "rlstm_utils").rglob("*.py")):
        rel = path.relative_to(paths.PROJECT_ROOT / "rlstm_utils")
        if rel.parts[0] == "cli" or rel.as_posix() == "report/build.py":
            continue
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for fn in [n for n in ast.walk(tree) if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef))]:
            if any(a.arg == "args" for a in fn.args.args + fn.args.kwonlyargs):
                found.append(f"{rel}:{fn.lineno} {fn.name}(args)")
            calls = [n for n in ast.walk(fn) if isinstance(n, ast.Call) and isinstance(n.func, ast.Attribute)]
            if fn.name != "main" and any(c.func.attr in ("parse_args", "parse_known_args") for c in calls):
                found.append(f"{rel}:{fn.lineno} {fn.name} parses a command line")
        for node in ast.walk(tree):
            if isinstance(node, (ast.List, ast.Tuple)) and any(
                    isinstance(e, ast.Constant) and isinstance(e.value, str) and e.value[:2] == "--"
                    and e.value[2:3].isalpha() for e in node.elts):
                found.append(f"{rel}:{node.lineno} an option in a list of arguments")
    assert not found, "\n".join(found)


def test_follow_config_puts_each_setting_where_it_lives():
    from rlstm_utils.surveillance.setup import follow_config

    cfg = follow_config(probe="radius", grid_m=3000.0, p_alert=0.1, lookahead_s=(30.0,), predictor="cv")
    assert cfg.probe == cfg.service_config.probe == "radius"                  # the service runs the probe asked
    assert (cfg.service.tracks.grid_m, cfg.service.alerts.p_alert, cfg.service.lookahead_s) == (3000.0, 0.1, (30.0,))


@pytest.mark.parametrize("argv, message", [
    (["nodes", "node", "--block", "0-0", "--halo", "-1"], "--halo must be an integer number of cells >= 0"),
    (["nodes", "node", "--block", "0-0", "--cut-x", "a"], "--cut-x must be comma-separated cell numbers"),
    (["nodes", "node", "--block", "0-0", "--cut-y", "1,1"], "--cut-y must be comma-separated cell numbers, none twice"),
    (["nodes", "node", "--block", "0-0", "--max-speed", "0"], "--max-speed must be a speed > 0 and <= 1,000 m/s"),
    (["nodes", "node", "--block", "0-0", "--snapshot-every", "-2"], "--snapshot-every must be an integer number of "
                                                                   "batches >= 0"),
    (["nodes", "router", "--replay", "x", "--give-up", "0"], "--give-up must be a number of seconds > 0"),
])
def test_the_deployment_refuses_a_bad_layout_setting_in_its_config_words(argv, message, capsys, monkeypatch):
    from rlstm_utils.nodes.layout import LayoutConfig

    monkeypatch.setenv(KEY_ENV, nodefeed.SEAL.hex())
    assert main([*argv, "--origin=36,120"]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err and len(err.strip().splitlines()) == 1
    with pytest.raises(ConfigError, match="LayoutConfig: halo must be"):
        LayoutConfig(halo=-1)
