"""Track files: the packaged examples, round trips and every loader error."""

import copy
import json
import math
import re

import gymnasium as gym
import numpy as np
import pytest

import robotino_gym  # noqa: F401  (registers the ids)
from robotino_gym.field import (
    Field,
    LLSFField,
    Track,
    check_track,
    example_tracks,
    load_tracks,
    save_tracks,
    spline_points,
)
from robotino_gym.field.tracks import A_MAX_RANGE, V_MAX_RANGE

VALID = {
    "tracks": [
        {
            "name": "a",
            "waypoints": [[1.0, 1.0], [2.0, 1.2], [3.0, 1.0]],
            "v_max": 0.5,
            "a_max": 0.35,
        },
        {"name": "b", "waypoints": [[1.0, 4.5], [2.0, 4.6]], "v_max": 0.3, "a_max": 0.2},
    ]
}


def test_example_tracks_load_and_pass_the_check():
    tracks = example_tracks()
    assert [t.name for t in tracks] == ["lane_change", "around_m9", "insertion_to_delivery"]
    for t in tracks:
        assert t.v_max == 0.5 and t.a_max == 0.35
        assert check_track(t, LLSFField()) >= 0.185


def test_round_trip_through_a_file(tmp_path):
    tracks = load_tracks(VALID)
    path = tmp_path / "tracks.json"
    save_tracks(tracks, path)
    assert load_tracks(path) == tracks
    save_tracks(tracks[:1], path)  # overwrite in place
    assert load_tracks(str(path)) == tracks[:1]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["tracks.json"]  # no temporary left
    assert json.loads(path.read_text())["tracks"][0]["waypoints"][1] == [2.0, 1.2]


def test_track_accepts_arrays_and_is_frozen():
    t = Track("arr", np.array([[0.5, 0.5], [1.0, 1.0]]), 0.5, 0.35)
    assert t.waypoints == ((0.5, 0.5), (1.0, 1.0))
    np.testing.assert_array_equal(t.points, [[0.5, 0.5], [1.0, 1.0]])
    with pytest.raises(AttributeError):
        t.v_max = 1.0  # type: ignore[misc]


def mutated(change):
    data = copy.deepcopy(VALID)
    change(data)
    return data


def _set(path, value):
    def change(data):
        target = data
        for key in path[:-1]:
            target = target[key]
        target[path[-1]] = value

    return change


def _delete(path):
    def change(data):
        target = data
        for key in path[:-1]:
            target = target[key]
        del target[path[-1]]

    return change


T1 = r"tracks\[1\] \('b'\)"
BAD = [
    (_delete(("tracks", 1, "v_max")), rf"{T1}: keys must be .* missing \['v_max'\]"),
    (_set(("tracks", 1, "vmax"), 0.5), rf"{T1}: .* unknown \['vmax'\]"),
    (_set(("tracks", 1, "name"), 3), r"tracks\[1\]: name must be a non-empty string, got 3"),
    (_set(("tracks", 1, "name"), ""), r"tracks\[1\] \(''\): name must be a non-empty string"),
    (_set(("tracks", 1, "name"), "a"), r"tracks\[1\] \('a'\): name 'a' is used"),
    (_set(("tracks", 1, "waypoints"), "abc"), rf"{T1}: waypoints must be a list .* got str"),
    (_set(("tracks", 1, "waypoints"), [[1.0, 1.0]]), rf"{T1}: waypoints must hold at least 2"),
    (_set(("tracks", 1, "waypoints", 1), [1.0, 2.0, 3.0]), rf"{T1}: waypoints\[1\] must be a pair"),
    (_set(("tracks", 1, "waypoints", 1), [1.0, "2"]), rf"{T1}: waypoints\[1\] must be a pair"),
    (_set(("tracks", 1, "waypoints", 1), [True, 2.0]), rf"{T1}: waypoints\[1\] must be a pair"),
    (_set(("tracks", 1, "waypoints", 1), [math.nan, 2.0]), rf"{T1}: waypoints\[1\] must be finite"),
    (_set(("tracks", 1, "waypoints", 0), [1.0, math.inf]), rf"{T1}: waypoints\[0\] must be finite"),
    (
        _set(("tracks", 1, "waypoints", 1), [5.7, 2.0]),
        rf"{T1}: waypoints\[1\] = \[5.7, 2.0\] is outside the field: .* \[0, 5.6\] m",
    ),
    (
        _set(("tracks", 0, "waypoints", 1), [1.0, 1.0]),
        r"tracks\[0\] \('a'\): waypoints\[1\] = \[1.0, 1.0\] repeats waypoints\[0\]",
    ),
    (
        _set(("tracks", 1, "v_max"), 0.0),
        rf"{T1}: v_max must be a finite number in \[0.001, 1.0\] m/s, got 0.0",
    ),
    (
        _set(("tracks", 1, "v_max"), "fast"),
        rf"{T1}: v_max must be a finite number in \[0.001, 1.0\] m/s",
    ),
    (_set(("tracks", 1, "v_max"), math.nan), rf"{T1}: v_max must be a finite number in"),
    (
        _set(("tracks", 1, "a_max"), -1),
        rf"{T1}: a_max must be a finite number in \[0.001, 5.0\] m/s\^2, got -1",
    ),
    (_set(("tracks",), []), r"'tracks' must be a non-empty list"),
    (_set(("tracks",), {"name": "a"}), r"'tracks' must be a non-empty list"),
    (_set(("tracks", 0), [1, 2]), r"tracks\[0\] must be an object, got list"),
    (_delete(("tracks",)), r"the top level must have exactly the key 'tracks'"),
    (_set(("extra",), 1), r"the top level must have exactly the key 'tracks'"),
]


@pytest.mark.parametrize(("change", "match"), BAD)
def test_loader_errors(change, match):
    with pytest.raises(ValueError, match=match):
        load_tracks(mutated(change))


@pytest.mark.parametrize(("change", "match"), BAD[:4])
def test_loader_errors_name_the_file(tmp_path, change, match):
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(mutated(change)))
    with pytest.raises(ValueError, match="bad.json: " + match):
        load_tracks(path)


def test_file_level_errors(tmp_path):
    with pytest.raises(ValueError, match="source must be a path or a mapping"):
        load_tracks([1, 2])  # type: ignore[arg-type]
    path = tmp_path / "broken.json"
    path.write_text('{"tracks": [\n  {"name": "a",}\n]}')
    with pytest.raises(ValueError, match=r"broken.json' is not valid JSON: .* line 2"):
        load_tracks(path)
    path.write_text(
        '{"tracks": [{"name": "a", "waypoints": [[NaN, 1], [2, 2]], "v_max": 1, "a_max": 1}]}'
    )
    with pytest.raises(
        ValueError, match=r"broken.json.*tracks\[0\].*waypoints\[0\] must be finite"
    ):
        load_tracks(path)
    with pytest.raises(ValueError, match="cannot be read"):
        load_tracks(tmp_path / "missing.json")


def test_field_bounds_follow_the_field():
    data = {"tracks": [{"name": "far", "waypoints": [[1, 1], [5.8, 1]], "v_max": 1, "a_max": 1}]}
    assert load_tracks(data, LLSFField(side=6.0))[0].waypoints[1] == (5.8, 1.0)
    with pytest.raises(ValueError, match=r"\[0, 5.0\] m"):
        load_tracks(data, Field(5.0))


def test_check_track_names_the_track_and_the_obstacle():
    # Straight through M5 (2.80, 2.80).
    through = Track("through_m5", ((2.0, 2.8), (3.6, 2.8)), 0.5, 0.35)
    with pytest.raises(
        ValueError, match=r"track 'through_m5': the robot enters M5 by .* radius 0.185"
    ):
        check_track(through, LLSFField())
    hugging = Track("hugging", ((1.0, 0.1), (1.0, 0.15), (1.1, 0.1)), 0.5, 0.35)
    with pytest.raises(ValueError, match=r"track 'hugging'.*wall_bottom"):
        check_track(hugging)
    # Every waypoint keeps 0.3 m, but the natural spline through the sharp, unevenly spaced
    # bend overshoots to 0.04 m from the left wall.
    overshoot = Track("overshoot", ((3.0, 4.7), (0.3, 4.7), (0.3, 4.5)), 0.5, 0.35)
    assert LLSFField().clearance(overshoot.points)[0].min() >= 0.3 - 1e-12
    with pytest.raises(ValueError, match=r"track 'overshoot': .* passes 4\.0 cm from wall_left"):
        check_track(overshoot)


def test_a_track_through_a_machine_names_the_file_the_waypoints_and_the_depth(tmp_path):
    # The third piece (waypoints 2 to 3) runs along y = 2.8 through M5 (centre (2.80, 2.80)), so
    # the robot's disk enters M5 by its radius plus the depth of the spline inside the machine.
    wp = [[1.0, 1.0], [1.5, 1.5], [2.0, 2.5], [3.6, 2.8]]
    path = tmp_path / "tracks.json"
    path.write_text(json.dumps({"tracks": [{**VALID["tracks"][0], "waypoints": wp}]}))
    field = LLSFField()
    samples = spline_points(wp)
    depth = -field.clearance(samples)[0].min()  # the spline's deepest point inside M5
    assert depth > 0
    expected = 100 * (0.185 + depth)
    with pytest.raises(ValueError) as err:
        gym.make("robotino_gym/SplineTracking-v1", tasks=str(path))
    message = str(err.value)
    assert message.startswith(
        f"track 'a': the robot enters M5 by {expected:.1f} cm between waypoints 2 and 3 of "
        f"tracks[0] in {path} (its spline passes {100 * depth:.1f} cm inside M5"
    )
    # A list of tracks is named by its index.
    with pytest.raises(ValueError, match=r"between waypoints 2 and 3 of tasks\[1\] \("):
        gym.make(
            "robotino_gym/SplineTracking-v1",
            tasks=[VALID["tracks"][1], {**VALID["tracks"][0], "waypoints": wp}],
        )


@pytest.mark.parametrize(
    ("key", "bounds", "unit"), [("v_max", V_MAX_RANGE, "m/s"), ("a_max", A_MAX_RANGE, "m/s^2")]
)
def test_track_files_and_gym_make_share_the_speed_and_acceleration_limits(
    tmp_path, key, bounds, unit
):
    low, high = bounds
    for value in (low, high):
        data = copy.deepcopy(VALID)
        data["tracks"][0][key] = value
        assert getattr(load_tracks(data)[0], key) == value
        gym.make("robotino_gym/SplineTracking-v1", tasks="examples", **{key: value})
    for value in (high * 1.001, low / 2):
        data = copy.deepcopy(VALID)
        data["tracks"][0][key] = value
        limit = f"{key} must be a finite number in [{low}, {high}]"
        with pytest.raises(ValueError, match=re.escape(f"tracks[0] ('a'): {limit} {unit}")):
            load_tracks(data)
        with pytest.raises(ValueError, match=re.escape(limit)):
            Track("a", ((1.0, 1.0), (2.0, 1.0)), **{"v_max": 0.5, "a_max": 0.35, key: value})
        with pytest.raises(ValueError, match=re.escape(limit)):
            gym.make("robotino_gym/SplineTracking-v1", tasks="examples", **{key: value})


def test_save_rejects_bad_input(tmp_path):
    with pytest.raises(ValueError, match="non-empty sequence of Track"):
        save_tracks([], tmp_path / "x.json")
    with pytest.raises(ValueError, match="names must be unique"):
        t = Track("same", ((1, 1), (2, 2)), 1, 1)
        save_tracks([t, t], tmp_path / "x.json")
    with pytest.raises(ValueError, match="bad entries at \\[1\\]"):
        save_tracks([t, {"name": "x"}], tmp_path / "x.json")  # type: ignore[list-item]
