"""Side-by-side pictures of a baked sample scene, rendered with Workbench (runs headless).

The scene's camera renders each key frame twice: once with the source action (the
reference, a pale ghost seen through X-ray, so penetrations show) and once with the
baked action (solid). The panes are put together with numpy: one row per key frame,
the reference on the left and the result on the right, with the obstacles in both.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np

from .blend import BODY_COLOR, BODY_MATERIAL, INFO_KEY, material

GHOST = (0.5, 0.68, 1.0, 0.4)  # the reference: pale see-through blue
RESULT = BODY_COLOR  # the bake: solid orange
PANE = (400, 300)  # pixels of one pane
GAP = 4  # pixels between panes
BACKGROUND = (0.93, 0.93, 0.93)


def _label(scene, camera, text: str, color):
    """A text object in the top-left corner of the camera's view, as a child of the camera."""
    import bpy

    curve = bpy.data.curves.new(f"label.{text}", 'FONT')
    curve.body = text
    curve.size = camera.data.ortho_scale * 0.07
    curve.materials.append(material(f"Label {text}", color))
    obj = bpy.data.objects.new(curve.name, curve)
    scene.collection.objects.link(obj)
    obj.parent = camera
    aspect = scene.render.resolution_y / scene.render.resolution_x
    half = camera.data.ortho_scale / 2.0
    obj.location = (-half * 0.95, half * aspect * 0.95 - curve.size, -1.0)
    return obj


def _render_pixels(scene, path: Path) -> np.ndarray:
    """Render the current frame to ``path`` and return its pixels ``(H, W, 3)``, top row first."""
    import bpy

    scene.render.filepath = str(path)
    bpy.ops.render.render(write_still=True)
    return load_png(path)


def save_png(pixels: np.ndarray, path: Path) -> Path:
    """Write ``pixels`` ``(H, W, 3)`` (0..1, top row first) as an 8-bit PNG."""
    import bpy

    height, width = pixels.shape[:2]
    image = bpy.data.images.new("mpcm_comparison", width, height, alpha=False)
    try:
        rgba = np.ones((height, width, 4), dtype=np.float32)
        rgba[..., :3] = pixels[::-1]
        image.pixels.foreach_set(rgba.reshape(-1))
        image.filepath_raw = str(path)
        image.file_format = 'PNG'
        image.save()
    finally:
        bpy.data.images.remove(image)
    return path


def load_png(path: Path) -> np.ndarray:
    """Pixels ``(H, W, 3)`` of a PNG, top row first (for checks)."""
    import bpy

    image = bpy.data.images.load(str(path))
    try:
        width, height = image.size
        pixels = np.empty(width * height * 4, dtype=np.float32)
        image.pixels.foreach_get(pixels)
    finally:
        bpy.data.images.remove(image)
    return pixels.reshape(height, width, 4)[::-1, :, :3]


def _setup_workbench(scene) -> None:
    scene.render.engine = 'BLENDER_WORKBENCH'
    scene.render.resolution_x, scene.render.resolution_y = PANE
    scene.render.resolution_percentage = 100
    scene.render.image_settings.file_format = 'PNG'
    scene.render.film_transparent = False
    scene.view_settings.view_transform = 'Standard'  # plain colours, no filmic grey-down
    scene.display.render_aa = '8'
    shading = scene.display.shading
    shading.light = 'STUDIO'
    try:
        shading.studio_light = 'paint.sl'  # lights the ground from above, so it reads as a floor
    except TypeError:  # not shipped with this Blender: keep its default studio light
        pass
    shading.color_type = 'MATERIAL'
    shading.show_shadows = False
    shading.show_cavity = False
    if scene.world is None:
        import bpy

        scene.world = bpy.data.worlds.new("World")
    scene.world.color = BACKGROUND


def render_comparison(scene, png_path: Path) -> Path:
    """Render ``scene`` (a baked sample scene) to ``png_path``: reference | result, one row per key frame.

    The scene's armature must have its baked action assigned (``action["mpcm"]`` names
    the source action). The baked action, the frame, the render size and the body's
    colour are put back afterwards and the temporary labels removed; the scene keeps
    the Workbench display settings.
    """
    import bpy

    from ..operators.compare import assign

    info = scene[INFO_KEY]
    rig = scene.objects[info["rig"]]
    baked = rig.animation_data.action
    source = bpy.data.actions[baked["mpcm"]["source_action"]]
    body = bpy.data.materials[BODY_MATERIAL]
    body_color, body_method = tuple(body.diffuse_color), body.surface_render_method
    frames = [int(f) for f in info["key_frames"]]
    saved = (scene.render.engine, scene.render.resolution_x, scene.render.resolution_y, scene.frame_current,
             scene.view_settings.view_transform)
    _setup_workbench(scene)
    camera = scene.camera
    titles = {"reference": "capture", "result": "MPCM bake"}
    labels = {"reference": _label(scene, camera, titles["reference"], (0.05, 0.15, 0.5, 1.0)),
              "result": _label(scene, camera, titles["result"], (0.4, 0.15, 0.0, 1.0))}
    columns = {}
    try:
        with tempfile.TemporaryDirectory() as tmp:
            for name, action, color in (("reference", source, GHOST), ("result", baked, RESULT)):
                assign(rig.animation_data, action, action.slots[0])
                body.diffuse_color = color
                body.surface_render_method = 'BLENDED' if color[3] < 1.0 else 'DITHERED'
                for key, label in labels.items():
                    label.hide_render = key != name
                panes = []
                for frame in frames:
                    labels[name].data.body = f"{titles[name]}, frame {frame}"
                    scene.frame_set(frame)
                    panes.append(_render_pixels(scene, Path(tmp) / f"{name}_{frame}.png"))
                columns[name] = panes
    finally:
        assign(rig.animation_data, baked, baked.slots[0])
        for label in labels.values():
            curve = label.data
            mats = list(curve.materials)
            bpy.data.objects.remove(label)
            bpy.data.curves.remove(curve)
            for mat in mats:
                bpy.data.materials.remove(mat)
        body.diffuse_color, body.surface_render_method = body_color, body_method
        scene.render.engine, scene.render.resolution_x, scene.render.resolution_y = saved[:3]
        scene.view_settings.view_transform = saved[4]
        scene.frame_set(saved[3])
    width, height = PANE
    sheet = np.full((len(frames) * (height + GAP) - GAP, 2 * width + GAP, 3), 0.25, dtype=np.float32)
    for row in range(len(frames)):
        y = row * (height + GAP)
        sheet[y:y + height, :width] = columns["reference"][row]
        sheet[y:y + height, width + GAP:] = columns["result"][row]
    return save_png(sheet, Path(png_path))
