"""Procedural profiles: ``real`` moves the layout statistics towards real buildings."""

from __future__ import annotations

import json

import numpy as np
import pytest

from flatlands.cli import main
from flatlands.scenes.layout_stats import layout_stats
from flatlands.scenes.procedural import (
    KIND_PARAMS,
    PROFILES,
    ProceduralConfig,
    generate_scene_with_layout,
    kind_params_of,
    profile_config,
)


def test_the_default_profile_is_the_embedded_data_set():
    assert profile_config("default") == ProceduralConfig()
    for kind in KIND_PARAMS:
        assert kind_params_of(kind, ProceduralConfig()) is KIND_PARAMS[kind]
    with pytest.raises(ValueError, match="choose default, real"):
        profile_config("photoreal")


def test_real_homes_get_larger_rooms_and_offices_stay():
    config = profile_config("real")
    apartment = kind_params_of("apartment", config)
    low, high = KIND_PARAMS["apartment"].room_area_m2
    assert apartment.room_area_m2 == pytest.approx((1.5 * low, 1.5 * high))
    assert apartment.min_side_m == pytest.approx(KIND_PARAMS["apartment"].min_side_m + 0.4)
    assert kind_params_of("office", config) is KIND_PARAMS["office"]
    with pytest.raises(ValueError, match="home_room_scale"):
        ProceduralConfig(home_room_scale=0.0)


def test_real_scenes_have_larger_rooms_and_fewer_obstacles():
    def medians(config):
        stats = [layout_stats(generate_scene_with_layout(index, 3, config)[0])
                 for index in range(8)]
        return (np.median(np.concatenate([s.room_areas_m2 for s in stats])),
                np.median([s.obstacle_fraction for s in stats]))

    default_room, default_obstacles = medians(profile_config("default"))
    real_room, real_obstacles = medians(profile_config("real"))
    assert real_room > 1.1 * default_room
    assert real_obstacles < default_obstacles


def test_build_records_the_profile_and_refuses_it_for_files(tmp_path, capsys):
    out = tmp_path / "real"
    assert main(["build", "--from", "procedural", "--scenes", "1", "--profile", "real",
                 "--per-scene", "2", "--out", str(out), "--quiet"]) == 0
    options = json.loads((out / ".build" / "config.json").read_text())["source_options"]
    assert options == {name: list(value) if isinstance(value, tuple) else value
                       for name, value in PROFILES["real"].items()}
    capsys.readouterr()
    with pytest.raises(SystemExit) as stopped:
        main(["build", "--from", "rosmap", str(tmp_path), "--profile", "real", "--out",
              str(tmp_path / "maps")])
    assert stopped.value.code == 2 and "--profile is for --from procedural" in \
        capsys.readouterr().err
