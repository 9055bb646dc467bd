"""Pair geometry far from the plane's origin: measured in the pair's own frame, not on the shared plane."""
import numpy as np
import pandas as pd
import pytest

from rlstm_utils.data import geo
from rlstm_utils.feeds import sbs
from rlstm_utils.surveillance import predict
from rlstm_utils.surveillance.conflicts import AlertConfig, Radius
from rlstm_utils.surveillance.service import Service, ServiceConfig
from rlstm_utils.surveillance.tracks import Grid

ORIGIN = (46.0, 8.0)


def _pair(east_km: float, north_km: float, sep_m: float, bearing: float, origin=ORIGIN):
    """Two points ``sep_m`` apart on ``bearing`` (degrees from north) around a centre ``east_km``,
    ``north_km`` from ``origin``: their latitudes and longitudes, and the WGS84 separation vector (e, n)."""
    lat_c, lon_c, _ = geo.enu_to_geodetic(east_km * 1e3, north_km * 1e3, 0.0, *origin, 0.0)
    e, n = 0.5 * sep_m * np.sin(np.radians(bearing)), 0.5 * sep_m * np.cos(np.radians(bearing))
    lat, lon, _ = geo.enu_to_geodetic(np.array([-e, e]), np.array([-n, n]), 0.0, lat_c, lon_c, 0.0)
    true_e, true_n, _ = geo.geodetic_to_enu(lat[1], lon[1], 0.0, lat[0], lon[0], 0.0)
    return lat, lon, float(np.hypot(true_e, true_n))


@pytest.mark.parametrize("east_km, north_km", [(0, 0), (100, 0), (1000, 0), (-1000, 300), (400, -600)])
@pytest.mark.parametrize("bearing", [0.0, 45.0, 90.0, 135.0])
def test_the_local_frame_gives_the_wgs84_separation_where_the_plane_does_not(east_km, north_km, bearing):
    g = Grid(origin=ORIGIN)
    lat, lon, true = _pair(east_km, north_km, 122.0, bearing)
    x, y = g.xy(lat, lon)
    e, n = g.local(x.mean(), y.mean(), x[1] - x[0], y[1] - y[0])
    assert float(np.hypot(e, n)) == pytest.approx(true, abs=1e-3)        # a millimetre
    if abs(east_km) >= 1000 and bearing in (45.0, 135.0):                  # the shear the frame takes out
        assert abs(np.hypot(x[1] - x[0], y[1] - y[0]) / true - 1) > 0.05
    # the pair search's widening covers the plane's stretch of that segment
    assert np.hypot(x[1] - x[0], y[1] - y[0]) <= true * g.stretch(x.mean(), y.mean()) + 1e-6


def _feed(sep: dict, east_km: float = 1000.0) -> list[str]:
    """Pairs flying east side by side at 15 m/s, 1,000 km east of the origin, each ``sep[name]`` metres
    apart on the north-east diagonal (noise-free, a report every 2 s for 60 s)."""
    rows = []
    for k, (name, d) in enumerate(sep.items()):
        t = np.arange(0.0, 60.0, 2.0)
        for tt in t:
            lat, lon, _ = _pair(east_km + 0.015 * tt, 5.0 * k, d, 45.0)
            rows += [(f"{name}_a", tt, lat[0], lon[0], 100.0), (f"{name}_b", tt, lat[1], lon[1], 100.0)]
    df = pd.DataFrame(rows, columns=["traj_id", "t", "lat", "lon", "alt"])
    df["flight_id"] = df.traj_id
    return list(sbs.to_sbs(df))


def test_a_pair_far_from_the_origin_alerts_on_its_true_separation():
    """Minima of 118 m: the pair 100 m apart alerts and its predicted separation is its true one; the
    pair 122 m apart does not, although the shared plane measures it 112.8 m apart there."""
    config = ServiceConfig(alerts=AlertConfig(min_h_m=118.0), status_every_s=0, probe="radius")
    service = Service(config, motion=predict.motion("cv"), radius={"cv": Radius.zero()}, origin=ORIGIN)
    ids = sbs.hex_idents([f"{p}_{s}" for p in ("near", "apart") for s in "ab"])
    alerts = [r for line in _feed({"near": 100.0, "apart": 122.0}) for r in service.step(line)]
    alerts += service.finish()
    new = [a for a in alerts if a["state"] == "new"]
    assert {(a["a"], a["b"]) for a in new} == {tuple(sorted((ids["near_a"], ids["near_b"])))}
    # within a metre: SBS positions have 6 decimals (~0.1 m), which a straight-line fit extrapolates; as at
    # the origin (the plane would say 92.5 m here)
    assert all(a["predicted_horizontal_m"] == pytest.approx(100.0, abs=1.0) for a in alerts)


def test_the_conflict_probability_of_a_far_pair_is_that_of_the_same_pair_at_the_origin():
    from rlstm_utils.surveillance import probability

    g, s = Grid(origin=ORIGIN), np.array([0.0, 10.0])
    sig = np.full((2, 2), 20.0)
    out = {}
    for east_km in (0.0, 1000.0):
        lat, lon, _ = _pair(east_km, 0.0, 80.0, 45.0)
        x, y = g.xy(lat, lon)
        pos = np.zeros((2, 2, 3))
        pos[:, :, 0], pos[:, :, 1] = x[:, None], y[:, None]
        out[east_km] = [probability.probe(pos, s, sig, sig, np.array([[0, 1]]), 50.0, 15.0, grid=grid)["probability"][0]
                        for grid in (g, None)]
    assert out[1000.0][0] == pytest.approx(out[0.0][0], rel=1e-5)       # in the pair's frame: the same
    assert out[1000.0][1] > 1.2 * out[0.0][1]                              # on the plane: closer, likelier
