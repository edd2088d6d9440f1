"""``walker_markers``: the walker drawn in the ``world`` frame as a ``MarkerArray``.

Four markers (ns / id): ``ground`` 0 (a line under the hip: the step's ground, on rough
terrain its own slope through its stance foot), ``legs`` 1 (stance leg, then swing
leg, coloured by which leg stands), ``hip`` 2 (a sphere), ``footprints`` 3 (the last
:data:`~biped_sim.model.sequencer.FOOTPRINTS` stance foot positions). The positions come from
:mod:`biped_sim.model.kinematics`; the messages are built once and updated in place.
"""
from __future__ import annotations

from typing import Sequence

from geometry_msgs.msg import Point
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker, MarkerArray

from biped_sim.model import kinematics
from biped_sim.model.sequencer import FOOTPRINTS
from biped_sim.ros import node_support

FRAME = "world"
#: leg colours: index k % 2 is the stance leg of step k
LEG_COLORS = (ColorRGBA(r=0.15, g=0.45, b=0.85, a=1.0), ColorRGBA(r=0.9, g=0.45, b=0.1, a=1.0))


def _marker(ns: str, marker_id: int, marker_type: int) -> Marker:
    m = Marker(ns=ns, id=marker_id, type=marker_type, action=Marker.ADD)
    m.pose.orientation.w = 1.0
    m.header.frame_id = FRAME
    m.frame_locked = False
    return m


class WalkerMarkers:
    """Owns the ``MarkerArray`` of the walker and updates it in place (:meth:`update`)."""

    def __init__(self) -> None:
        self.ground = _marker("ground", 0, Marker.LINE_LIST)
        self.ground.scale.x = 0.01
        self.ground.color = ColorRGBA(r=0.3, g=0.3, b=0.3, a=1.0)
        self.ground.points = [Point(), Point()]
        self.legs = _marker("legs", 1, Marker.LINE_LIST)
        self.legs.scale.x = 0.03
        self.legs.points = [Point(), Point(), Point(), Point()]
        self.hip = _marker("hip", 2, Marker.SPHERE)
        self.hip.scale.x = self.hip.scale.y = self.hip.scale.z = 0.12
        self.hip.color = ColorRGBA(r=0.2, g=0.2, b=0.2, a=1.0)
        self.feet = _marker("footprints", 3, Marker.CUBE_LIST)
        self.feet.scale.x, self.feet.scale.y, self.feet.scale.z = 0.08, 0.04, 0.01
        self.feet.color = ColorRGBA(r=0.1, g=0.6, b=0.2, a=1.0)
        self.markers = [self.ground, self.legs, self.hip, self.feet]
        self.array = MarkerArray(markers=self.markers)
        self._colored_step = -1

    def update(self, ns: int, state: Sequence[float], *, k: int, foot_x: float,
               foot_world: tuple[float, float], footprints: Sequence[tuple[float, float]],
               leg_length: float, slope: float = 0.0) -> MarkerArray:
        """The array at sim time ``ns`` for the state of step ``k`` (stance foot at ``foot_x``
        along the step's ground, at ``foot_world`` (X, Z) in the world; the ground falls by
        ``slope`` rad along the walk: the step's own on rough terrain; ``footprints`` in the
        world frame).

        Leg colours and footprints change only when ``k`` does.
        """
        th, ga = float(state[0]), float(state[2])
        hx, hz = kinematics.hip(th, foot_x, leg_length)
        sx, sz = kinematics.swing_foot(th, ga, foot_x, leg_length)
        for m in self.markers:
            node_support.set_stamp(m.header.stamp, ns)

        def world(x: float, z: float) -> tuple[float, float]:
            return kinematics.in_world(x, z, foot_x, foot_world, slope)

        g0, g1 = self.ground.points
        g0.x, g0.z = world(hx - 3.0, 0.0)
        g1.x, g1.z = world(hx + 3.0, 0.0)
        p0, p1, p2, p3 = self.legs.points
        p0.x, p0.z = foot_world
        hx, hz = world(hx, hz)
        p1.x, p1.z, p2.x, p2.z = hx, hz, hx, hz
        p3.x, p3.z = world(sx, sz)
        if self._colored_step != k:
            stance, swing = LEG_COLORS[k % 2], LEG_COLORS[(k + 1) % 2]
            self.legs.colors = [stance, stance, swing, swing]
            self.feet.points = [Point(x=X, z=Z + 0.005) for X, Z in footprints[-FOOTPRINTS:]]
            self._colored_step = k
        self.hip.pose.position.x, self.hip.pose.position.z = hx, hz
        return self.array
