"""Golden digests of procedural scenes: the generator's output for fixed ``(seed, index,
config)`` must not change when the code is reorganised.

Each digest is a SHA-256 over every array of the :class:`BEVScene` (dtype, shape and
bytes), its resolution, origin and metadata, and the numeric content of the
:class:`ProceduralLayout` returned with it, written in a representation-independent way
(plain tuples of strings and floats rounded to 1e-6, in the generator's order), so that the
digest does not depend on the classes the layout is made of. The literals were computed
from the generator before its refactoring into several modules (issue 12).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from typing import Any

import numpy as np
import pytest

from flatlands.scenes import procedural
from flatlands.scenes.procedural import ProceduralConfig, generate_scene_with_layout

BARE = ProceduralConfig(furnish=False)
COARSE = ProceduralConfig(resolution_m=0.05)
OFFICES = ProceduralConfig(kind_weights=(0.0, 1.0, 0.0))
WIDE_DOORS = ProceduralConfig(door_width_m=(1.9, 2.2))  # plans redrawn, rooms walled up

CONFIGS: dict[str, ProceduralConfig] = {
    "default": ProceduralConfig(), "bare": BARE, "coarse": COARSE, "offices": OFFICES,
    "wide_doors": WIDE_DOORS, "wide_doors_one_attempt": WIDE_DOORS}


def _number(value: Any) -> str:
    return repr(round(float(value), 6))


def _plain(value: Any) -> Any:
    """Nested tuples of strings: floats rounded to 1e-6, ints and strings as they are."""
    if isinstance(value, bool | np.bool_):
        return str(bool(value))
    if isinstance(value, int | np.integer):
        return str(int(value))
    if isinstance(value, float | np.floating):
        return _number(value)
    if isinstance(value, str):
        return value
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return tuple(_plain(getattr(value, f.name)) for f in dataclasses.fields(value))
    if isinstance(value, dict):
        return tuple((str(k), _plain(v)) for k, v in sorted(value.items()))
    return tuple(_plain(v) for v in value)


def layout_content(layout: Any) -> tuple:
    """The layout's decisions, independent of the types that hold them."""
    rooms = tuple((_plain((room.rect.x0, room.rect.y0, room.rect.x1, room.rect.y1)),
                   room.role, room.room_type, str(room.group)) for room in layout.rooms)
    gaps = tuple(tuple((_plain(gap.segment()), _plain(gap.rooms)) for gap in gaps)
                 for gaps in (layout.doors, layout.openings))
    furniture = tuple(
        (item.kind, _plain((item.x0, item.y0, item.x1, item.y1, item.height_m,
                            item.seat_height_m)), item.style, item.back, str(item.room))
        for item in layout.furniture)
    return (layout.kind, layout.footprint, rooms, _plain(layout.group_types), gaps,
            _plain([tuple(cut) for cut in layout.corner_cuts]),
            _plain([tuple(notch) for notch in layout.notches]), furniture,
            _plain((layout.interior_wall_m, layout.exterior_wall_m, layout.furnish_level,
                    layout.walled_up, layout.attempts, layout.n_groups)),
            _plain(layout.non_rectangular))


def scene_digest(index: int, seed: int, config: ProceduralConfig) -> str:
    scene, layout = generate_scene_with_layout(index, seed, config)
    digest = hashlib.sha256()
    for name in ("floor", "height", "valid"):
        array = np.ascontiguousarray(getattr(scene, name))
        digest.update(f"{name}:{array.dtype.str}:{array.shape}".encode())
        digest.update(array.tobytes())
    assert scene.camera_candidates is None
    meta = scene.metadata
    digest.update(repr((_number(scene.resolution_m), _plain(scene.origin_m), meta.source,
                        meta.scene_id, meta.source_path, _number(meta.floor_height_m),
                        meta.axis_transform)).encode())
    digest.update(json.dumps(meta.extra, sort_keys=True).encode())
    digest.update(repr(layout_content(layout)).encode())
    return digest.hexdigest()


GOLDEN: dict[tuple[str, int, int], str] = {
    ('default', 0, 0): "b231e14e0a4babce6184353ce3b2be1bbab188f265ad8b311aa3ab3560be6e08",
    ('default', 0, 1): "52653d202fb793e25d623df47926e3e52bc39b365d92a85572adf6493751bc86",
    ('default', 0, 2): "3abbbe7c05317002d4074aca872811bd9e8c136e4df355dcf978ed39f5fda9c8",
    ('default', 0, 3): "fd6904affc4d8d79184d900d9f0ea131a47a89bc19a1c7e3ade8f1c80f142c3d",
    ('default', 0, 4): "1f88927d076582f14fb9c9fa3070ea36e88c58bddb68311448c36aceedecd1d7",
    ('default', 0, 5): "1c415507e8d0e32cc4bd623869a46f40c2835ffdd90c5dd3d2af92fdce8a332a",
    ('default', 0, 6): "666d9833a20245cd390370b5c476b007fa7ff1dfa347663765f4c42514e5495e",
    ('default', 0, 7): "b3a7300e45b7bab7f348c8886b4e0f71df365f99bd5519df911d2de650ad0f2a",
    ('default', 0, 8): "f41d858333b35311c6ce4a568180a163b7243ab4a93992e70615edb31abd89c1",
    ('default', 0, 9): "4d689cc9c0f8e617258d858825d7ddb88d3ed438522eeccf6116709088359f7d",
    ('default', 0, 10): "2de57c672e69f7d64265fa0277e9e5222ba5e14a8bfdfd52c7c3e1cf383b28eb",
    ('default', 0, 11): "ff70645b30bca69c60edbf93a225e9731bf7634088dd4e031bf54bb02f49b2f5",
    ('bare', 0, 0): "f0ebb2a60d6a7f91c9c6ce5836e8207c0a84f247cea88a5b5099e5719b30ae58",
    ('bare', 0, 1): "52653d202fb793e25d623df47926e3e52bc39b365d92a85572adf6493751bc86",
    ('bare', 0, 2): "6b4d0e6fec2d782b2bdaa0e91a002812020e65845e33add8ea20e5876f94d206",
    ('bare', 0, 3): "952a3b946f4b38835b4ca8f3af778d03e0d4eab74425e46f4218f726ac529a2e",
    ('bare', 0, 4): "728819a348586069ee7fe202c8a59ba662251be11c0be219c43cd856a09a19b1",
    ('bare', 0, 5): "1a17d5a7f788d01df154c07582ff24760c2c8504ff222811e9fba91373915a8e",
    ('bare', 0, 6): "666d9833a20245cd390370b5c476b007fa7ff1dfa347663765f4c42514e5495e",
    ('bare', 0, 7): "0e4d90a61bd5dff767b530f9e3b8c4a8a978c9f623f27d9602eda4d312156341",
    ('bare', 0, 8): "2bf7d63be556d46b62ae3c1064454f31d7dbaed09e720a5abd74144a3a5774ab",
    ('bare', 0, 9): "f38610b179ad0c0ffefe55b875505f6b13451c8721d4efc8702225a1708b8900",
    ('bare', 0, 10): "38b3867059f98ba2a6a01fa3bb00246c7748c94646564bf677fb636842c9ef59",
    ('bare', 0, 11): "de2f2964e2108a8cb3dca56b3ce75e33383548eeade7eadcf06173e5a3a2724e",
    ('default', 3, 0): "cbd2aec9ec201a15fe6548039fde9972eef4e3ee57f4321bf96fd60d516640d6",
    ('default', 3, 1): "e980ff3f668852709a5837d450eedf69d47b646314797721ab73cae1144cf310",
    ('default', 3, 2): "c77bb89e1e74bd3d441b2599ac46a5749dd3487245828cbf5787eec3d3ad9821",
    ('default', 3, 3): "49f9e9dfb80d370bb2910944550beaffe041f63c62c6311bbb6687c3818c7d17",
    ('bare', 3, 0): "cbd2aec9ec201a15fe6548039fde9972eef4e3ee57f4321bf96fd60d516640d6",
    ('bare', 3, 1): "ef31db4511cfb05d6632af343a16652f5060ab569e66ec7428ae1ca7974c3e30",
    ('bare', 3, 2): "38d07f79d9b24fd25c7ac5e9e93a98c38760033bd7a9f1b7366d2098883c6d79",
    ('bare', 3, 3): "6044bb7a0b21974e5c2f510fbb5836ec930dc6444739ccc497dc8a5139b74968",
    ('coarse', 5, 0): "4ffd1bf2adff8a259b4b0bde791011c95b052dfcca16c086c181f10799e30fcc",
    ('coarse', 5, 1): "2bcc506185248bd72602d7d8de21cef2a34fa5caaa61beafd0b638c4eb0eadb6",
    ('coarse', 5, 2): "5b3298eee6da49823138221452638caaa36eedd531b2bae41cc2a06b2e696df4",
    ('offices', 7, 0): "2ffadfe2824b8842b553666204a6ccd1e1fb1eaa4878a6bc4f24b73673a5a993",
    ('offices', 7, 1): "0e7d35a0c800aa4c6120407d58c6558a4b9aa956b48c70f9ccd682f3319c478d",
    ('offices', 7, 2): "7b65925f0cea7d13635ff4de3d6129fb684a0c95f8ed59379808690f07969da4",
    ('offices', 7, 3): "0c1b3e996077024b02b7f08c9a4c905c28f731ef703a41ef587326005f4d5578",
    ("wide_doors", 21, 0): "9101b37af34942a55a6e1c37189c9fad065181f42b7622d1b5fd5e8e3e484b68",
    ("wide_doors", 21, 1): "f2f04ee344c471f9d946032fdb2fc0635e48975285e2a92e189f69456c7ec15b",
    ("wide_doors_one_attempt", 21, 0):
        "4d76f4c46083c284721440383f63f89b1fab4494d562227ae81f40e57c8fac5a",
    ("wide_doors_one_attempt", 21, 1):
        "974b53799b8658833b3e17f87fcab2c85e5f9ea785e83faf3aaaf022ff90bf8c",
}
"""``(config, seed, index)`` -> digest, from the generator before the refactoring."""


CASES = [("default", 0, i) for i in range(12)] + [("bare", 0, i) for i in range(12)] + \
    [("default", 3, i) for i in range(4)] + [("bare", 3, i) for i in range(4)] + \
    [("coarse", 5, i) for i in range(3)] + [("offices", 7, i) for i in range(4)] + \
    [("wide_doors", 21, i) for i in range(2)] + [("wide_doors_one_attempt", 21, i)
                                                 for i in range(2)]


@pytest.mark.parametrize(("name", "seed", "index"), CASES)
def test_scene_matches_its_golden_digest(name, seed, index, monkeypatch):
    if name == "wide_doors_one_attempt":  # the last attempt at once: rooms walled up
        monkeypatch.setattr(procedural, "MAX_ATTEMPTS", 1)
    assert scene_digest(index, seed, CONFIGS[name]) == GOLDEN[(name, seed, index)]


def test_golden_cases_reach_the_redraw_and_walled_up_paths(monkeypatch):
    assert generate_scene_with_layout(1, 21, WIDE_DOORS)[1].attempts > 1
    monkeypatch.setattr(procedural, "MAX_ATTEMPTS", 1)
    assert generate_scene_with_layout(1, 21, WIDE_DOORS)[1].walled_up > 0
