"""Edits of a scene XML before loading: resolution, crop window, integrator settings, and the
*planted defects* of the regression tests (each models a bug a real-time port might have).

:class:`SceneDoc` wraps the parsed XML; it is a :class:`~mitsuba_fabric.jobs.render.SceneXML`, so
it loads through the one scene loader (relative paths against the scene's folder, errors at the
user's lines).
"""
from __future__ import annotations

import os
import xml.etree.ElementTree as ET

import numpy as np

from ...imageio import window_problem
from ...model.errors import FabricError
from ..render import SceneXML

TWIST_KEYS = ("ply_twist", "fibre_twist", "cover_twist")
COVER_KEYS = ("cover_bandwidth", "cover_thickness", "cover_twist", "cover_bsdf")


class SceneDoc(SceneXML):
    """A scene XML with the edits of the reference tools; ``notes`` lists the edits applied."""

    def __init__(self, path, root=None, lines=None):
        super().__init__(path, root, lines)
        self.notes: list[str] = []

    # ---- generic helpers ------------------------------------------------------------------
    def defaults(self) -> dict[str, str]:
        return {d.get("name"): d.get("value") for d in self.root.findall("default")}

    def _value(self, text):
        if text is not None and text.startswith("$"):
            return self.defaults().get(text[1:], text)
        return text

    def sensors(self):
        s = list(self.root.iter("sensor"))
        if not s:
            raise FabricError(f"{self.path}: the scene has no <sensor>")
        return s

    def integrator(self):
        it = self.root.find("integrator")
        if it is None:
            raise FabricError(f"{self.path}: the scene has no <integrator>")
        return it

    def film_size(self) -> tuple[int, int]:
        film = self.films()[0]
        vals = {el.get("name"): self._value(el.get("value")) for el in film.findall("integer")}
        try:
            return int(vals.get("width", 768)), int(vals.get("height", 576))
        except ValueError as e:
            raise FabricError(f"{self.path}: film size is not an integer: {e}") from e

    def fabrics(self):
        fabs = [s for s in self.root.iter("shape") if s.get("type") == "fabric"]
        if not fabs:
            raise FabricError(f"{self.path}: the scene has no <shape type=\"fabric\">")
        return fabs

    @staticmethod
    def fabric_params(shape):
        """name -> element for every named child of a fabric shape."""
        return {el.get("name"): el for el in shape if el.get("name")}

    # ---- render settings ------------------------------------------------------------------
    def set_crop(self, x: int, y: int, w: int, h: int) -> "SceneDoc":
        """Render only the window [x, x + w) x [y, y + h) of the film; pixels are identical to
        the same pixels of the full-frame render (same rays, same filter)."""
        problem = window_problem((x, y, w, h), *self.film_size())
        if problem:
            raise FabricError(problem)
        super().set_crop(x, y, w, h)
        return self

    def set_integrator_param(self, name: str, value) -> "SceneDoc":
        it = self.integrator()
        tag = "boolean" if isinstance(value, bool) else "integer" if isinstance(value, int) else "float"
        for el in list(it):
            if el.get("name") == name:
                it.remove(el)
        v = str(value).lower() if isinstance(value, bool) else repr(value) if isinstance(value, float) else str(value)
        ET.SubElement(it, tag, {"name": name, "value": v})
        return self

    # ---- planted defects ------------------------------------------------------------------
    def flip_twist(self) -> "SceneDoc":
        """Negate every twist (ply, fibre, cover): S <-> Z, a sign-convention bug."""
        n = 0
        for shape in self.fabrics():
            for name, el in self.fabric_params(shape).items():
                if name.rsplit(".", 1)[-1] in TWIST_KEYS:
                    v = float(self._value(el.get("value")))
                    if v != 0.0:
                        el.set("value", repr(-v))
                        n += 1
        if n == 0:
            raise FabricError(f"{self.path}: flip_twist: no non-zero twist to flip")
        self.notes.append(f"flip_twist: {n} twists negated")
        return self

    def swap_radii(self) -> "SceneDoc":
        """Swap R1 (radius_width) and R2 (radius_height) of every yarn type that has both."""
        n = 0
        for shape in self.fabrics():
            p = self.fabric_params(shape)
            for name, el in p.items():
                if name.endswith(".radius_width"):
                    other = p.get(name[: -len("radius_width")] + "radius_height")
                    if other is None:
                        continue
                    a, b = el.get("value"), other.get("value")
                    if float(self._value(a)) != float(self._value(b)):
                        el.set("value", b)
                        other.set("value", a)
                        n += 1
        if n == 0:
            raise FabricError(f"{self.path}: swap_radii: no yarn type with R1 != R2")
        self.notes.append(f"swap_radii: {n} yarn types")
        return self

    def remove_cover(self) -> "SceneDoc":
        """Drop the metallic cover of every covered yarn type (cover_bandwidth -> 0)."""
        n = 0
        for shape in self.fabrics():
            for el in list(shape):
                name = el.get("name") or ""
                key = name.rsplit(".", 1)[-1]
                if key in COVER_KEYS:
                    if key == "cover_bandwidth" and float(self._value(el.get("value"))) > 0:
                        n += 1
                    shape.remove(el)
        if n == 0:
            raise FabricError(f"{self.path}: remove_cover: no yarn type has a cover")
        self.notes.append(f"remove_cover: {n} yarn types")
        return self

    def weave_matrix(self, shape) -> np.ndarray:
        from ...model.weave import resolve_weave
        p = self.fabric_params(shape)
        value = self._value(p["weave"].get("value")) if "weave" in p else "plain"
        text = value.strip()
        if os.path.splitext(text)[1] and ";" not in text and "\n" not in text:
            text = os.path.join(os.path.dirname(self.path), text)
        return resolve_weave(text)

    def shift_weave(self, ends: int = 1) -> "SceneDoc":
        """Shift the weave by ``ends`` warp ends (the weave unit's columns rolled): an off-by-one
        in a port's weave lookup."""
        from ...model.weave import format_matrix_text
        for shape in self.fabrics():
            W = self.weave_matrix(shape)
            shifted = np.roll(W, ends, axis=1)
            text = format_matrix_text(shifted, row_sep="; ", col_sep="")
            self._set(shape, "string", "weave", text)
            if np.array_equal(shifted, W):
                raise FabricError(f"{self.path}: shift_weave: the weave is invariant under a shift of {ends}")
        self.notes.append(f"shift_weave: {ends} end(s)")
        return self

    def shift_camera(self, dx_pixels: float = 0.5, dy_pixels: float = 0.0) -> "SceneDoc":
        """Shift the image by a fraction of a pixel (principal-point offset; Mitsuba measures it
        in film widths / heights): a half-pixel convention bug (pixel corner vs centre)."""
        w, h = self.film_size()
        for s in self.sensors():
            self._set(s, "float", "principal_point_offset_x", repr(dx_pixels / w))
            self._set(s, "float", "principal_point_offset_y", repr(dy_pixels / h))
        self.notes.append(f"shift_camera: ({dx_pixels}, {dy_pixels}) px")
        return self

def image_colour_shift(rgb: np.ndarray, factors=(1.05, 1.0, 1.0)) -> np.ndarray:
    """A 5 % colour shift (default: red channel x 1.05), e.g. a wrong white balance or albedo."""
    return np.asarray(rgb, np.float64) * np.asarray(factors)


def image_srgb_as_linear(rgb: np.ndarray) -> np.ndarray:
    """sRGB/linear mix-up: the port writes sRGB-encoded values where linear ones are expected."""
    from ...imageio import srgb_oetf
    x = np.maximum(np.asarray(rgb, np.float64), 0.0)
    return np.where(x <= 1.0, srgb_oetf(np.minimum(x, 1.0)), 1.055 * x ** (1 / 2.4) - 0.055)

