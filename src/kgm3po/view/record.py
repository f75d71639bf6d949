"""One episode as a Rerun recording: what the wrist camera saw, where things truly were, what the graph believed.

Entity layout (every entity on the ``step`` timeline of its episode's recording; reset is step 0):

- ``wrist/rgb`` (the policy's image), ``wrist/depth`` (metres), ``wrist/mask`` (instance ids, labelled by an
  annotation context); ``scan/<camera>`` the four scan views at reset (static);
- ``world/table`` (static), ``world/truth`` every object's true box (simulator geometry), ``world/ee`` the
  end-effector frame;
- ``world/belief/nodes`` a box per graph node, labelled with the node's label and its flags (``seen``: in view
  this step, ``moved``, ``held``), the goal node in gold; ``world/belief/edges/<relation>`` one line strip per
  typed edge, one colour per relation; ``belief/flags`` the flags and ``belief/edges`` the triples as values;
- ``action/<entry>``, ``reward/<term>`` and ``reward/total``, ``status/success``, ``status/stage`` (the task's
  ``stage_index``) with ``status/stage_name``, and ``status/value`` when the policy has a value estimate.

Rerun stores and serves the data; nothing of the viewer is written here (docs/viewer.md).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from kgm3po.knowledge.boxes import Box
from kgm3po.knowledge.graph import SceneGraph
from kgm3po.knowledge.relations import RELATIONS
from kgm3po.measure.graph_quality import reference_graph
from kgm3po.sim.scene import SCAN_CAMERAS, WRIST_CAMERA

ACTION_NAMES = ("dx", "dy", "dz", "rx", "ry", "rz", "grip")
"""The 7 action entries (``sim/controller.py``)."""
SCAN_SIZE = 128
"""Pixels per side of the logged scan views."""
GOAL_COLOUR = (255, 200, 0)
SEEN_COLOUR = (60, 140, 255)
REMEMBERED_COLOUR = (150, 150, 170)
TRUTH_COLOUR = (60, 200, 90)
RELATION_COLOURS = {
    "on": (230, 60, 60),
    "under": (160, 60, 230),
    "inside": (255, 140, 0),
    "contains": (200, 120, 40),
    "in_front_of": (0, 170, 170),
    "behind": (0, 110, 200),
    "left_of": (120, 200, 0),
    "right_of": (200, 200, 0),
    "near": (140, 140, 140),
}
"""One colour per relation (the keys are ``knowledge.relations.RELATIONS``)."""
assert set(RELATION_COLOURS) == set(RELATIONS)


def blueprint() -> rrb.Blueprint:
    """The layout: the 3-D scene left; wrist images, scan views and the scalars right."""
    wrist = [rrb.Spatial2DView(origin=f"wrist/{k}", name=f"wrist {k}") for k in ("rgb", "depth", "mask")]
    scans = [rrb.Spatial2DView(origin=f"scan/{c}", name=c) for c in SCAN_CAMERAS]
    series = [rrb.TimeSeriesView(origin=o, name=o) for o in ("reward", "action", "status", "learning")]
    eye = rrb.EyeControls3D(position=(0.05, -0.5, 0.4), look_target=(0.5, 0.0, 0.05), eye_up=(0.0, 0.0, 1.0))
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(origin="world", name="scene, truth and belief", eye_controls=eye),
            rrb.Vertical(rrb.Horizontal(*wrist), rrb.Horizontal(*scans), rrb.Tabs(*series), row_shares=[2, 1, 2]),
            column_shares=[3, 2],
        ),
        rrb.TimePanel(timeline="step", state="expanded"),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
    )


def yaw_quaternion(yaw: float) -> list[float]:
    """xyzw quaternion of a rotation about world z."""
    return [0.0, 0.0, float(np.sin(yaw / 2)), float(np.cos(yaw / 2))]


def boxes3d(
    boxes: list[Box], labels: list[str], colours: list[tuple[int, int, int]], radius: float, show_labels: bool
) -> rr.Boxes3D:
    return rr.Boxes3D(
        show_labels=show_labels,
        centers=[b.centre for b in boxes],
        half_sizes=[b.extent / 2 for b in boxes],
        quaternions=[yaw_quaternion(b.yaw) for b in boxes],
        labels=labels,
        colors=colours,
        radii=radius,
    )


def node_flags(graph: SceneGraph, slot: int, held: str | None) -> list[str]:
    """The flags a node shows: ``seen`` (in the wrist view this step), ``moved``, ``held``."""
    node = graph.nodes[slot]
    assert node is not None
    flags = ["seen"] if node.visible else []
    if node.moved:
        flags.append("moved")
    if held is not None and node.key == held:
        flags.append("held")
    return flags


class EpisodeRecorder:
    """Logs one episode of ``env`` into ``rec``: ``reset`` after the env's reset, ``step`` after each step."""

    def __init__(self, rec: rr.RecordingStream, env: Any) -> None:
        self.rec, self.env = rec, env
        self.truth = reference_graph(env)  # the true boxes
        self.instances = list(env.sim.scene.instances)

    # ------------------------------------------------------------------ episode
    def reset(self, obs: dict[str, Any], info: dict[str, Any]) -> None:
        rec, env = self.rec, self.env
        rec.log("wrist/mask", rr.AnnotationContext([(i + 1, n) for i, n in enumerate(self.instances)]), static=True)
        for cam in SCAN_CAMERAS:  # the scene graph's initial build looks through these before the first step
            rec.log(f"scan/{cam}", rr.Image(env.sim.render(cam, SCAN_SIZE, SCAN_SIZE, "full").rgb), static=True)
        model, data = env.sim.model, env.sim.data
        table = model.geom("table").id
        top = data.geom_xpos[table] + [0.0, 0.0, model.geom_size[table][2]]
        rec.log(  # the table's top face, a thin slab under the objects
            "world/table",
            rr.Boxes3D(
                centers=[top - [0, 0, 0.002]],
                half_sizes=[[*model.geom_size[table][:2], 0.002]],
                colors=[(215, 205, 185)],
                fill_mode="solid",
            ),
            static=True,
        )
        rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        rec.log("status/goal", rr.TextDocument(str(info.get("goal", ""))), static=True)
        frame = self._wrist_frame()
        self.truth.reset(frame, np.random.default_rng(0))
        self._log(0, obs, frame, None, 0.0, info, None)

    def step(
        self,
        step: int,
        obs: dict[str, Any],
        action: np.ndarray,
        reward: float,
        info: dict[str, Any],
        value: float | None = None,
    ) -> None:
        frame = self._wrist_frame()
        self.truth.step(frame)
        self._log(step, obs, frame, action, reward, info, value)

    # ------------------------------------------------------------------ internals
    def _wrist_frame(self) -> Any:
        """The wrist frame with depth and instances: the graph's own when it has one, else rendered here."""
        env = self.env
        if env.kg is not None and env.kg.last_frame is not None:
            return env.kg.last_frame
        return env.sim.render(WRIST_CAMERA, mode=env.render_quality, depth=True, segmentation="objects")

    def _log(self, step: int, obs: dict, frame: Any, action: Any, reward: float, info: dict, value: Any) -> None:
        rec = self.rec
        rec.set_time("step", sequence=step)
        rgb = obs["rgb"].transpose(1, 2, 0) if "rgb" in obs else frame.rgb
        rec.log("wrist/rgb", rr.Image(rgb))
        depth_mm = np.clip(frame.depth * 1000.0, 0, np.iinfo(np.uint16).max).astype(np.uint16)  # WebGL-friendly
        rec.log("wrist/depth", rr.DepthImage(depth_mm, meter=1000.0))
        rec.log("wrist/mask", rr.SegmentationImage(frame.segmentation + 1))
        self._log_truth()
        pos, quat = self.env.sim.tcp_pose()
        rec.log("world/ee", rr.Transform3D(translation=pos, quaternion=rr.Quaternion(xyzw=[*quat[1:], quat[0]])))
        rec.log("world/ee", rr.TransformAxes3D(0.08))
        if self.env.kg is not None:
            self._log_belief()
        if action is not None:
            for name, a in zip(ACTION_NAMES, np.asarray(action).reshape(-1), strict=True):
                rec.log(f"action/{name}", rr.Scalars(float(a)))
            for term, r in info.get("reward_terms", {}).items():
                rec.log(f"reward/{term}", rr.Scalars(float(r)))
            rec.log("reward/total", rr.Scalars(float(reward)))
        rec.log("status/success", rr.Scalars(float(bool(info.get("success", False)))))
        stage = int(info.get("privileged", {}).get("stage", 0))
        rec.log("status/stage", rr.Scalars(float(stage)))
        names = ["start", *(s.name for s in self.env.task.stages)]
        rec.log("status/stage_name", rr.TextDocument(names[stage]))
        if value is not None:
            rec.log("status/value", rr.Scalars(float(value)))

    def _log_truth(self) -> None:
        g = self.truth.graph
        nodes = [g.nodes[i] for i in g.present() if i != 0]
        self.rec.log(
            "world/truth",
            boxes3d([n.box for n in nodes], [n.label for n in nodes], [TRUTH_COLOUR] * len(nodes), 0.001, False),  # type: ignore[union-attr]
        )

    def _log_belief(self) -> None:
        kg = self.env.kg
        g = kg.graph
        held = getattr(kg.source, "held", None)
        goal = int(kg.tensors.goal_node)
        slots = g.present()
        flags = [node_flags(g, i, held) for i in slots]
        labels = [g.nodes[i].label + (f" [{', '.join(f)}]" if f else "") for i, f in zip(slots, flags, strict=True)]  # type: ignore[union-attr]
        colours = [
            GOAL_COLOUR if i == goal else SEEN_COLOUR if "seen" in f else REMEMBERED_COLOUR
            for i, f in zip(slots, flags, strict=True)
        ]
        rec = self.rec
        rec.log("world/belief/nodes", boxes3d([g.nodes[i].box for i in slots], labels, colours, 0.002, True))  # type: ignore[union-attr]
        rec.log(
            "belief/flags",
            rr.AnyValues(
                key=[g.nodes[i].key for i in slots],  # type: ignore[union-attr]
                label=[g.nodes[i].label for i in slots],  # type: ignore[union-attr]
                seen=["seen" in f for f in flags],
                moved=["moved" in f for f in flags],
                held=["held" in f for f in flags],
                goal=[i == goal for i in slots],
            ),
        )
        centres = {g.nodes[i].key: g.nodes[i].box.centre for i in slots}  # type: ignore[union-attr]
        triples = g.triples()
        rec.log(
            "belief/edges",
            rr.AnyValues(
                subject=[a for a, _, _ in triples],
                relation=[r for _, r, _ in triples],
                object=[b for _, _, b in triples],
            ),
        )
        for relation in RELATIONS:
            edges = [(a, b) for a, r, b in triples if r == relation]
            if edges:
                rec.log(
                    f"world/belief/edges/{relation}",
                    rr.LineStrips3D(
                        [[centres[a], centres[b]] for a, b in edges],
                        colors=[RELATION_COLOURS[relation]] * len(edges),
                        radii=0.0015,
                    ),
                )
            else:
                rec.log(f"world/belief/edges/{relation}", rr.Clear(recursive=False))
