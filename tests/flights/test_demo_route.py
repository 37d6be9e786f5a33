"""The embedded demo route must be flyable in its own world: it follows streets, never through buildings."""

import numpy as np

from flights.spec import load_demo_spec
from mission import route_from_spec
from sim.city import build_city

CLEARANCE_M = 10.0  # vertical margin over anything within LATERAL_M of the path
LATERAL_M = 6.0


def test_demo_route_clears_every_building_of_its_world():
    spec = load_demo_spec()
    route = route_from_spec(spec.mission)
    mesh = build_city(spec.vehicle.sim.world_seed).to_trimesh()
    path = np.asarray(route.path_ned())  # N x 3 (north, east, down) through every item, home to home
    assert len(path) >= 6

    samples = []  # (east, north, planned altitude) every metre along the path
    for a, b in zip(path, path[1:]):
        n = max(2, int(np.linalg.norm(b[:2] - a[:2])) + 1)
        for t in np.linspace(0.0, 1.0, n):
            p = a + (b - a) * t
            samples.append((p[1], p[0], -p[2]))
    samples = np.array(samples)
    offsets = np.array([(dx, dy) for dx in (-LATERAL_M, 0, LATERAL_M) for dy in (-LATERAL_M, 0, LATERAL_M)])
    origins = np.concatenate([np.c_[samples[:, :2] + o, np.full(len(samples), 1000.0)] for o in offsets])
    planned = np.tile(samples[:, 2], len(offsets))
    loc, ray, _ = mesh.ray.intersects_location(
        origins, np.tile([0.0, 0.0, -1.0], (len(origins), 1)), multiple_hits=False
    )
    ground = np.zeros(len(origins))
    ground[ray] = loc[:, 2]

    cruising = planned >= 25.0  # take-off and landing legs pass over the park's trees on purpose
    assert cruising.sum() > 0.8 * len(planned)
    worst = np.argmax(ground[cruising] - planned[cruising])
    margin = planned[cruising][worst] - ground[cruising][worst]
    assert margin >= CLEARANCE_M, (
        f"the demo route passes {margin:.1f} m over an obstacle at {origins[cruising][worst][:2]} (ENU)"
    )
