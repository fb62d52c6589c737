"""Runs inside Blender (``blender -b --factory-startup --python blender_render.py --
request.json``): imports a glTF/GLB with Blender's glTF importer and renders frames of its
animation with the Workbench engine (material colours, studio light) to PNG, from an
orthographic camera, over a light floor at y = 0.

request.json: {"path": ..., "fps": <integral scene rate>, "frames": [keyframe indices],
"out": <folder>, "centre": [x, y, z] (the file's y-up frame), "scale": <metres across the
view>, "elevation": <degrees>, "azimuth": <degrees about the up axis, from +x towards +z
in our y-up frame (the GIF renderer's matplotlib azimuth, about its (x, -z, y) axes, is
this one negated: its default +20 is this -20)>, "size": <pixels>}. Writes
<out>/glb_frame_<index>.png.
"""

import json
import math
import os
import sys

import bpy
from bpy_extras.io_utils import axis_conversion
from mathutils import Vector

sys.path.insert(0, os.path.dirname(__file__))
import blender_compat

blender_compat.patch_importers()
TO_BLENDER = axis_conversion(from_forward="-Z", from_up="Y")


def setup(request: dict) -> None:
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    scene.render.fps, scene.render.fps_base = int(request["fps"]), 1.0
    bpy.ops.import_scene.gltf(filepath=request["path"])
    scene.render.engine = "BLENDER_WORKBENCH"
    scene.display.shading.light = "STUDIO"
    scene.display.shading.color_type = "MATERIAL"
    scene.render.resolution_x = scene.render.resolution_y = int(request["size"])
    scene.view_settings.view_transform = "Standard"  # the materials' colours, as in the GIF
    scene.world = bpy.data.worlds.new("white")
    scene.world.color = (1.0, 1.0, 1.0)
    centre = TO_BLENDER @ Vector(request["centre"])
    bpy.ops.mesh.primitive_plane_add(size=request["scale"], location=(centre.x, centre.y, 0.0))
    floor = bpy.context.active_object
    floor.data.materials.append(bpy.data.materials.new("floor"))
    floor.data.materials[0].diffuse_color = (0.9, 0.9, 0.9, 1.0)
    camera = bpy.data.objects.new("camera", bpy.data.cameras.new("camera"))
    camera.data.type, camera.data.ortho_scale = "ORTHO", request["scale"]
    scene.collection.objects.link(camera)
    scene.camera = camera
    elevation, azimuth = math.radians(request["elevation"]), math.radians(request["azimuth"])
    towards = TO_BLENDER @ Vector(
        (
            math.cos(elevation) * math.cos(azimuth),
            math.sin(elevation),
            math.cos(elevation) * math.sin(azimuth),
        )
    )
    camera.location = centre + 10.0 * towards
    camera.rotation_euler = (-towards).to_track_quat("-Z", "Y").to_euler()


def main() -> None:
    with open(sys.argv[sys.argv.index("--") + 1]) as f:
        request = json.load(f)
    setup(request)
    scene = bpy.context.scene
    for index in request["frames"]:
        scene.frame_set(int(index))
        scene.render.filepath = os.path.join(request["out"], f"glb_frame_{index:03d}.png")
        bpy.ops.render.render(write_still=True)


main()
