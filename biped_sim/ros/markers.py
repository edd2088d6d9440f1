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

from rclpy.serialization import serialize_message

from biped_sim.model import kinematics
from biped_sim.model.sequencer import FOOTPRINTS
from biped_sim.ros import node_support
from biped_sim.ros.cdr_patch import CdrPatch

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
    """Owns the ``MarkerArray`` of the walker; :meth:`update` returns its CDR bytes.

    The array is serialized once a step (the leg colours and footprints change with the
    step) and between those its stamps and positions are written into the bytes in place
    (:class:`~biped_sim.ros.cdr_patch.CdrPatch`: 95 us a publish saved). :attr:`array` and
    :attr:`markers` are the message objects with the values of the last update.
    """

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
        self._markers = [self.ground, self.legs, self.hip, self.feet]
        self._array = MarkerArray(markers=self._markers)
        self._colored_step = -1
        self._last = None
        # per update: the four stamps, then x and z of the ground's two points, the legs' four
        # points and the hip
        self._places = [(p, a) for p in (*self.ground.points, *self.legs.points,
                                         self.hip.pose.position) for a in ("x", "z")]
        self._cdr = CdrPatch(self._array, lambda: serialize_message(self._array), self._assign,
                             ("time",) * len(self._markers) + ("d",) * len(self._places))

    @property
    def array(self) -> MarkerArray:
        if self._last is not None:
            self._assign(self._last)
        return self._array

    @property
    def markers(self) -> list:
        return self.array.markers

    def _assign(self, values) -> None:
        n = len(self._markers)
        for m, ns in zip(self._markers, values[:n]):
            node_support.set_stamp(m.header.stamp, ns)
        for (obj, attr), v in zip(self._places, values[n:]):
            setattr(obj, attr, v)

    def update(self, ns: int, state: Sequence[float], *, k: int, foot_x: float,
               foot_world: tuple[float, float], footprints: Sequence[tuple[float, float]],
               leg_length: float, slope: float = 0.0) -> bytes:
        """The array's CDR bytes at sim time ``ns`` for the state of step ``k`` (stance foot
        at ``foot_x`` along the step's ground, at ``foot_world`` (X, Z) in the world; the
        ground falls by ``slope`` rad along the walk: the step's own on rough terrain;
        ``footprints`` in the world frame).

        Leg colours and footprints change only when ``k`` does.
        """
        th, ga = float(state[0]), float(state[2])
        hx, hz = kinematics.hip(th, foot_x, leg_length)
        sx, sz = kinematics.swing_foot(th, ga, foot_x, leg_length)

        def world(x: float, z: float) -> tuple[float, float]:
            return kinematics.in_world(x, z, foot_x, foot_world, slope)

        hwx, hwz = world(hx, hz)
        # the legs' line list: stance foot -> hip, hip -> swing foot
        values = (ns, ns, ns, ns, *world(hx - 3.0, 0.0), *world(hx + 3.0, 0.0),
                  *foot_world, hwx, hwz, hwx, hwz, *world(sx, sz), hwx, hwz)
        self._last = values
        if self._colored_step != k:
            stance, swing = LEG_COLORS[k % 2], LEG_COLORS[(k + 1) % 2]
            self.legs.colors = [stance, stance, swing, swing]
            self.feet.points = [Point(x=X, z=Z + 0.005) for X, Z in footprints[-FOOTPRINTS:]]
            # the layout: the strings and sequences are fixed but the footprints' number
            out = self._cdr.rebuild(values, layout_key=(len(self.legs.colors), len(self.feet.points)))
            self._colored_step = k          # only once the new template stands
            return out
        return self._cdr.encode(values)
