from __future__ import annotations

import gzip
import io
import json
import zipfile
from pathlib import Path

import numpy as np
import pytest

from llm_assist.world import files
from llm_assist.world.files import ScenarioFileError
from tests.support.tiny import simple_scenario


def test_round_trip_equal_and_byte_identical(tmp_path: Path) -> None:
    s = simple_scenario()
    p = files.save_scenario(s, tmp_path)
    assert p.name == "tiny-0.scn.npz"
    back = files.load_scenario(p)
    assert files.scenario_equal(s, back)
    assert files.scenario_to_bytes(back) == p.read_bytes()
    assert back.num_iterations == 150 and back.num_history == 20
    assert back.traffic_lights.red_at(back.index(0)) == ["c0"]
    assert back.observation(0).tokens == ("lead", "cone")
    assert back.tracks.observation(0).tokens == ("lead",)  # the cone appears at sample 10
    assert np.load(p)["ego_states"].shape == (170, 11)  # plain numpy can read it


def _rewrite(data: bytes, edit_header=None, edit_arrays=None) -> bytes:  # type: ignore[no-untyped-def]
    zin = zipfile.ZipFile(io.BytesIO(data))
    out = io.BytesIO()
    with zipfile.ZipFile(out, "w") as zout:
        for name in zin.namelist():
            raw = zin.read(name)
            if name == "scenario.json" and edit_header:
                header = json.loads(raw)
                edit_header(header)
                raw = json.dumps(header).encode()
            if name.endswith(".npy") and edit_arrays:
                arr = np.load(io.BytesIO(raw))
                arr = edit_arrays(name[:-4], arr)
                if arr is None:
                    continue
                b = io.BytesIO()
                np.save(b, arr)
                raw = b.getvalue()
            zout.writestr(name, raw)
    return out.getvalue()


def _error(data: bytes) -> ScenarioFileError:
    with pytest.raises(ScenarioFileError) as info:
        files.scenario_from_bytes(data, "bad.scn.npz")
    assert "bad.scn.npz" in str(info.value)
    return info.value


def test_truncated_file() -> None:
    data = files.scenario_to_bytes(simple_scenario())
    err = _error(data[: len(data) // 2])
    assert err.field == "<archive>"


def test_wrong_version() -> None:
    data = files.scenario_to_bytes(simple_scenario())
    err = _error(_rewrite(data, edit_header=lambda h: h.update(version=99)))
    assert err.field == "version" and "99" in err.message


def test_missing_field() -> None:
    data = files.scenario_to_bytes(simple_scenario())
    err = _error(_rewrite(data, edit_header=lambda h: h["map"]["lanes"][1].pop("baseline")))
    assert err.field == "map.lanes[1].baseline" and "missing" in err.message


def test_nan_in_map_and_in_states() -> None:
    data = files.scenario_to_bytes(simple_scenario())

    def nan_map(h: dict) -> None:  # type: ignore[type-arg]
        h["map"]["lanes"][0]["baseline"][3][1] = float("nan")

    err = _error(_rewrite(data, edit_header=nan_map))
    assert err.field == "map.lanes[0].baseline" and "non-finite" in err.message

    def nan_ego(name: str, arr: np.ndarray) -> np.ndarray:
        if name == "ego_states":
            arr = arr.copy()
            arr[5, 3] = np.nan
        return arr

    assert _error(_rewrite(data, edit_arrays=nan_ego)).field == "ego_states"


def test_missing_array_and_wrong_shape() -> None:
    data = files.scenario_to_bytes(simple_scenario())
    drop = _rewrite(data, edit_arrays=lambda n, a: None if n == "track_valid" else a)
    assert _error(drop).field == "track_valid"
    short = _rewrite(data, edit_arrays=lambda n, a: a[:-1] if n == "ego_states" else a)
    assert _error(short).field == "ego_states"


def test_unknown_route_and_type() -> None:
    data = files.scenario_to_bytes(simple_scenario())
    bad_route = _rewrite(data, edit_header=lambda h: h["route_roadblock_ids"].append("zz"))
    assert _error(bad_route).field == "route_roadblock_ids"
    bad_type = _rewrite(data, edit_header=lambda h: h["tracks"]["types"].__setitem__(0, "ufo"))
    assert _error(bad_type).field == "tracks.types"


def test_folder_reports_bad_and_keeps_good(tmp_path: Path) -> None:
    for i in range(3):
        files.save_scenario(simple_scenario(token=f"ok-{i}"), tmp_path)
    (tmp_path / "broken.scn.npz").write_bytes(b"not a zip")
    (tmp_path / "gz.scn.npz").write_bytes(gzip.compress(b"{}"))
    report = files.load_folder(tmp_path)
    assert sorted(s.token for s in report.scenarios) == ["ok-0", "ok-1", "ok-2"]
    assert sorted(Path(e.path).name for e in report.errors) == ["broken.scn.npz", "gz.scn.npz"]


def _set_array(target: str, index: tuple[int, ...], value: float):  # type: ignore[no-untyped-def]
    def edit(name: str, arr: np.ndarray) -> np.ndarray:
        if name == target:
            arr = arr.copy()
            arr[index] = value
        return arr

    return edit


def _set_header(*path_and_value):  # type: ignore[no-untyped-def]
    *path, value = path_and_value

    def edit(h: dict) -> None:  # type: ignore[type-arg]
        for key in path[:-1]:
            h = h[key]
        h[path[-1]] = value

    return edit


@pytest.mark.parametrize("edit_header,edit_arrays,field,needle", [
    # Coordinates that are finite but overflow every squared distance downstream.
    (_set_header("map", "lanes", 0, "baseline", 3, 1, 1e200), None, "map.lanes[0].baseline[3]",
     "outside"),
    (_set_header("map", "roadblocks", 0, "polygon", 1, [1e308, 0.0]), None,
     "map.roadblocks[0].polygon[1]", "outside"),
    (_set_header("map", "lanes", 0, "left_boundary", 0, [0.0, -1e250]), None,
     "map.lanes[0].left_boundary[0]", "outside"),
    (_set_header("mission_goal", 0, 1e300), None, "mission_goal[0, X]", "outside"),
    (None, _set_array("ego_states", (7, 1), 1e200), "ego_states[7, Y]", "outside"),
    (None, _set_array("ego_states", (9, 3), -5e3), "ego_states[9, VELOCITY_X]", "outside"),
    (None, _set_array("track_states", (12, 0, 0), 1e300), "track_states[12, 0, X]", "outside"),
    (None, _set_array("track_states", (12, 0, 3), -4.0), "track_states[12, 0, LENGTH]",
     "outside"),
    # Mission, map attributes, lights and vehicle.
    (_set_header("route_roadblock_ids", []), None, "route_roadblock_ids", "empty route"),
    (_set_header("map", "lanes", 0, "speed_limit_mps", -5.0), None,
     "map.lanes[0].speed_limit_mps", "-5"),
    (_set_header("map", "lanes", 0, "speed_limit_mps", 1e300), None,
     "map.lanes[0].speed_limit_mps", "outside"),
    (None, _set_array("traffic_light_status", (30, 0), 9), "traffic_light_status[30, 'c0']",
     "unknown status code 9"),
    (_set_header("vehicle", "width_m", -2.0), None, "vehicle.width_m", "outside"),
    (_set_header("vehicle", "wheel_base_m", 1e200), None, "vehicle.wheel_base_m", "outside"),
])
def test_values_that_would_crash_a_run_are_rejected_on_load(edit_header, edit_arrays, field: str,
                                                            needle: str) -> None:
    data = files.scenario_to_bytes(simple_scenario())
    err = _error(_rewrite(data, edit_header=edit_header, edit_arrays=edit_arrays))
    assert err.field == field and needle in err.message, str(err)


def test_invalid_track_states_are_not_range_checked() -> None:
    """Samples where a track is not observed hold no state: any value there is ignored."""
    s = simple_scenario()
    data = files.scenario_to_bytes(s)
    invalid = np.argwhere(~s.tracks.valid)
    assert len(invalid)
    t, n = (int(i) for i in invalid[0])
    back = files.scenario_from_bytes(_rewrite(data, edit_arrays=_set_array(
        "track_states", (t, n, 0), 1e300)), "ok.scn.npz")
    assert back.tracks.num_tracks == s.tracks.num_tracks
