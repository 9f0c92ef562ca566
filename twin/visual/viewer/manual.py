"""Manual mode: joint sliders (deg) pose the robot; the handle position is shown.

:class:`ManualMode` is handed nothing but the scene: it poses the scene's own robot model
(:attr:`twin.visual.viewer.base.ViewerScene.poser`, the loop closed analytically) and runs no
simulation.
"""

from __future__ import annotations

from typing import Any

from twin.units import deg_to_rad
from twin.visual.viewer.base import Frame, ViewerScene

__all__ = ["ManualMode"]


class ManualMode:
    """The manual mode (see the module docstring)."""

    name = "Manual"

    def setup(self, scene: ViewerScene) -> None:
        """The "Manual" folder: one slider per actuated joint (deg) and the handle read-out."""
        self.scene = scene
        gui = scene.server.gui
        with gui.add_folder("Manual", expand_by_default=False):
            self._gui_joints = [
                gui.add_slider(f"{n} (deg)", min=-180.0, max=180.0, step=0.5, initial_value=0.0)
                for n in scene.joint_names
            ]
            self._gui_handle = gui.add_markdown("")
        for h in self._gui_joints:
            h.on_update(scene.record_event(h.label))
            h.on_update(self._on_joint_slider)

    def deactivate(self) -> None:
        """Nothing runs in manual mode."""

    def teardown(self) -> None:
        """Nothing to stop."""

    def set_joints_deg(self, q_deg: list[float]) -> None:
        """Set the sliders (deg, one per joint); the next frame poses the robot there."""
        if len(q_deg) != len(self._gui_joints):
            raise ValueError(
                f"need {len(self._gui_joints)} joint angles ({self.scene.joint_names}), "
                f"got {len(q_deg)}"
            )
        for h, v in zip(self._gui_joints, q_deg, strict=True):
            h.value = float(v)  # type: ignore[misc]  # viser setter

    def _on_joint_slider(self, event: Any) -> None:
        if event.client is None:
            return
        with self.scene.lock:
            if self.scene.mode != "Manual":
                self.scene.set_mode("Manual")

    def on_frame(self, frame: Frame) -> bool:
        """Pose the robot at the sliders' angles."""
        scene = self.scene
        q = deg_to_rad([float(h.value) for h in self._gui_joints])
        scene.poser.set_joint_angles(q)
        scene.robot.sync(scene.poser.data)
        scene.ghost.visible = False
        scene.patient.hide()
        if frame.lines_due:
            scene.clear_lines()
            if scene.handle_site >= 0:
                x, y = scene.poser.handle_xy()[0] * 1e3
                self._gui_handle.content = f"Handle at x = {x:.1f} mm, y = {y:.1f} mm"
            scene.set_status("**Manual** — joint sliders pose the robot")
        return True
