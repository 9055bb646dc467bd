"""Hostile settings, in code and on the command line: a config refuses a value of the wrong type or range in one
line naming the field (never a traceback deep in a run), and no output of follow or nodes lands on an input, on
another output or on a file the calibration writes."""
import os

import nodefeed
import pytest

from rlstm_utils.cli import main
from rlstm_utils.core.errors import ConfigError
from rlstm_utils.feeds import feed
from rlstm_utils.surveillance.service import ServiceConfig
from rlstm_utils.surveillance.setup import follow_config

ORIGIN = "--origin=36.0,120.0"


@pytest.mark.parametrize("settings, message", [
    (dict(lookahead_s="10,20"), "lookahead_s must be a tuple of seconds"),
    (dict(origin="36,120"), "origin must be (latitude, longitude) in degrees"),
    (dict(origin=(float("nan"), 0.0)), "origin must be (latitude, longitude)"),
    (dict(origin=(91.0, 500.0)), "origin must be (latitude, longitude)"),
    (dict(sbs_zone="Mars/Olympus"), "sbs_zone: expected a time zone"),
    (dict(capacity=0), "capacity must be an integer >= 2"),
    (dict(max_tracks=0), "max_tracks must be an integer >= 1"),
    (dict(window=0), "window must be an integer >= 2"),
    (dict(probe_step_s=0), "probe_step_s must be a number of seconds > 0"),
    (dict(max_age_s=-1), "max_age_s must be a number of seconds > 0"),
    (dict(confirm_points=0), "confirm_points must be an integer >= 1"),
    (dict(live="yes"), "live must be True or False"),
    (dict(service="x"), "service must be ServiceConfig"),
    (dict(alerts=None), "alerts must be AlertConfig"),
])
def test_a_setting_of_the_wrong_type_or_range_is_refused_where_it_is_made(settings, message):
    with pytest.raises(ConfigError, match=message.replace("(", r"\(").replace(")", r"\)")):
        follow_config(**settings)


def test_settings_given_as_text_or_lists_in_code_mean_what_the_command_line_means():
    cfg = follow_config(calibration="/tmp/radius.json", lookahead_s=[10.0, 30.0], sbs_zone="utc")
    assert str(cfg.calibration) == "/tmp/radius.json" and cfg.calibration.name == "radius.json"
    assert cfg.service.lookahead_s == (10.0, 30.0) and cfg.service.sbs_zone is None
    assert ServiceConfig(sbs_zone="Europe/Paris").sbs_zone == "Europe/Paris"
    with pytest.raises(TypeError, match="base must be a FollowConfig"):
        follow_config(ServiceConfig(), min_h_m=60.0)


def test_many_failed_reconnects_wait_at_most_the_cap():
    assert feed.backoff_wait(0.0, 3000) == 0.0 and feed.backoff_wait(1.0, 3000, rng=lambda: 0.999) <= 60.0


@pytest.fixture
def replay(tmp_path):
    path = tmp_path / "feed.sbs"
    path.write_text("\n".join(nodefeed.lines()[:40]) + "\n")
    return path


def _refused(capsys, argv, message):
    assert main([str(a) for a in argv]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and "Traceback" not in err and len(err.splitlines()) == 1, err


def test_follow_refuses_alerts_and_status_both_on_stdout(replay, capsys):
    _refused(capsys, ["follow", "--replay", replay, "--alerts", "-", "--status", "-"], "both on stdout")


def test_follow_refuses_alerts_into_a_file_the_calibration_writes(replay, tmp_path, capsys):
    cal = tmp_path / "c.json"
    _refused(capsys, ["follow", "--replay", replay, "--calibration", cal, "--alerts", tmp_path / "c_spread_kf.json"],
             "is a file the calibration writes beside --calibration")


def test_follow_takes_utc_in_any_case(replay, tmp_path):
    assert main(["follow", "--replay", str(replay), "--sbs-tz", "utc", "--status-every", "0",
                 "--probe", "radius"]) == 0


def test_nodes_local_refuses_an_alerts_file_that_is_the_replay_by_a_hard_link(replay, tmp_path, capsys):
    linked = tmp_path / "alerts.jsonl"
    os.link(replay, linked)
    before = replay.read_bytes()
    _refused(capsys, ["nodes", "local", "--replay", replay, "--alerts", linked, "--nodes", "1", ORIGIN],
             "is also --replay")
    assert replay.read_bytes() == before


def test_nodes_local_refuses_an_alerts_file_that_is_its_motion_settings(replay, tmp_path, capsys):
    params = tmp_path / "physics.json"
    params.write_text("{}")
    _refused(capsys, ["nodes", "local", "--replay", replay, "--alerts", params, "--motion-params", params, "--nodes",
                      "1", ORIGIN], "is also --motion-params")
    assert params.read_text() == "{}"


def test_nodes_local_refuses_a_calibration_folder_and_a_missing_motion_file_at_once(replay, tmp_path, capsys):
    _refused(capsys, ["nodes", "local", "--replay", replay, "--alerts", tmp_path / "a.jsonl", "--calibration",
                      tmp_path, "--nodes", "1", ORIGIN], "--calibration")
    _refused(capsys, ["nodes", "local", "--replay", replay, "--alerts", tmp_path / "a.jsonl", "--motion-params",
                      tmp_path / "none.json", "--nodes", "1", ORIGIN], "--motion-params")


def test_nodes_local_refuses_nodes_with_cuts_and_an_empty_replay(replay, tmp_path, capsys):
    _refused(capsys, ["nodes", "local", "--replay", replay, "--alerts", tmp_path / "a.jsonl", "--nodes", "4",
                      "--cut-x", "0", ORIGIN], "give --nodes or --cut-x/--cut-y, not both")
    empty = tmp_path / "empty.sbs"
    empty.write_text("")
    _refused(capsys, ["nodes", "local", "--replay", empty, "--alerts", tmp_path / "a.jsonl", "--nodes", "1", ORIGIN],
             "the file is empty")
