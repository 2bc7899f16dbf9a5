"""The sleeve's fit rule and the world parameters."""

import math

import numpy as np
import pytest

from capsim.loop import sleeve as sleeves
from capsim.loop.task import World
from capsim.world import scene as scenes


class _Stub:
    """A scene reduced to what the sleeve looks at: its opening and the limb."""

    def __init__(self, opening: np.ndarray, capsules: np.ndarray):
        self.opening, self.capsules = opening, capsules

    def site_pose(self, name: str) -> np.ndarray:
        assert name == scenes.SLEEVE_SITE
        return self.opening

    def limb_capsules_world(self) -> np.ndarray:
        return self.capsules


def _hull_of_point_and_disc(d: float, r: float) -> float:
    """Perimeter of the convex hull of a point at distance d from the centre of a disc of radius r."""
    return 2.0 * math.sqrt(d * d - r * r) + r * (2.0 * math.pi - 2.0 * math.acos(r / d))


def test_sleeve_slack_is_the_opening_perimeter_less_the_loop_around_the_limb():
    radius, r = 0.11, 0.04
    opening = np.eye(4)  # the plane x = 0; the grip point is radius above the centre, at (0, 0, 0.11)
    limb = np.array([[-0.3, 0.0, -0.05, 0.3, 0.0, -0.05, r]])  # crosses the plane at right angles
    slack = sleeves.sleeve_slack(_Stub(opening, limb), radius, samples=400)
    expected = 2.0 * math.pi * radius - _hull_of_point_and_disc(0.16, r)
    assert slack == pytest.approx(expected, abs=2e-4)
    # A limb that does not reach the plane is not in the sleeve at all.
    assert sleeves.sleeve_slack(_Stub(opening, limb + [0.5, 0, 0, 0.5, 0, 0, 0]), radius) is None
    # Far below the grip the loop cannot reach round it: the sleeve snags.
    low = limb - [0, 0, 0.3, 0, 0, 0.3, 0]
    assert sleeves.sleeve_slack(_Stub(opening, low), radius) < 0.0


def test_the_sleeve_starts_around_the_hand_and_watches_for_both_failures():
    built = scenes.build_scene("participant1", "dressing", start_height=0.05)
    sleeve = sleeves.Sleeve()
    assert sleeve.update(built) is None
    assert sleeve.entered and sleeve.slack > 0.0
    assert built.sleeve_encircles(2)  # the opening is across the hand, not at the fingertips
    tight = sleeves.Sleeve(radius=0.02)
    assert tight.update(built) == "snag"


@pytest.mark.parametrize("field, value", [("motion_period_s", 0.0), ("sleeve_radius_m", -0.1),
                                          ("motion_amplitude_m", math.nan), ("cloth_modulus_pa", 0.0),
                                          ("cloth_thickness_m", 0.5), ("wipe_pressure_pa", -1.0),
                                          ("arm_gains", "stiff")])
def test_world_rejects_impossible_parameters(field, value):
    with pytest.raises(ValueError, match=field):
        World(**{field: value})
