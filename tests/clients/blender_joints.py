"""Runs inside Blender (``blender -b --factory-startup --python blender_joints.py --
request.json answer.json``; Blender's own Python and bpy, with blender_compat's fixes):
imports each requested BVH or glTF file with Blender's bundled importers into an empty
scene and writes, for every keyframe of the imported armature's animation, the world
position of every bone's head (the joints) in the file's own frame and units: the
importers turn y-up files z-up, and the inverse of that turn is applied back.

request.json: a list of {"path": ..., "fps": <scene frame rate for a glTF file, whose
keyframes are in seconds>, "animation": <a glTF animation's name, or null: the first>}.
answer.json: a list, per file, of {"frames": [...], "joints": {bone name: [[x, y, z] per
keyframe]}}.
"""

import json
import os
import sys

import bpy
from bpy_extras.io_utils import axis_conversion

sys.path.insert(0, os.path.dirname(__file__))
import blender_compat

blender_compat.patch_importers()
# The importers' default turn from a y-up file (forward -Z) to Blender's z-up space.
TO_FILE = axis_conversion(from_forward="-Z", from_up="Y").inverted()


def import_file(item: dict) -> None:
    bpy.ops.wm.read_factory_settings(use_empty=True)
    path = item["path"]
    if path.lower().endswith(".bvh"):
        bpy.ops.import_anim.bvh(
            filepath=path,
            global_scale=1.0,
            frame_start=1,
            use_fps_scale=False,
            update_scene_fps=True,
            update_scene_duration=True,
            rotate_mode="NATIVE",
            axis_forward="-Z",
            axis_up="Y",
        )
    else:
        bpy.context.scene.render.fps = int(item["fps"])
        bpy.context.scene.render.fps_base = 1.0
        bpy.ops.import_scene.gltf(filepath=path)


def armature_and_action(animation: str | None) -> tuple:
    armatures = [o for o in bpy.context.scene.objects if o.type == "ARMATURE"]
    if len(armatures) != 1:
        raise SystemExit(f"expected one armature, found {len(armatures)}")
    armature = armatures[0]
    action = armature.animation_data.action if armature.animation_data else None
    if animation is not None:  # the glTF importer names an action <animation>_<armature>
        action = bpy.data.actions.get(f"{animation}_{armature.name}")
        if action is None:
            names = [a.name for a in bpy.data.actions]
            raise SystemExit(f"no action for animation {animation!r} (actions: {names})")
        armature.animation_data.action = action
    if action is None:
        raise SystemExit("the imported armature has no animation")
    return armature, action


def joint_positions(item: dict) -> dict:
    import_file(item)
    armature, action = armature_and_action(item.get("animation"))
    frames = sorted({round(k.co.x, 4) for c in action.fcurves for k in c.keyframe_points})
    scene = bpy.context.scene
    joints = {bone.name: [] for bone in armature.pose.bones}
    for frame in frames:
        whole = int(frame // 1)
        scene.frame_set(whole, subframe=frame - whole)
        for bone in armature.pose.bones:
            position = TO_FILE @ (armature.matrix_world @ bone.head)
            joints[bone.name].append(list(position))
    return {"frames": frames, "joints": joints}


def main() -> None:
    args = sys.argv[sys.argv.index("--") + 1 :]
    with open(args[0]) as f:
        request = json.load(f)
    answer = [joint_positions(item) for item in request]
    with open(args[1], "w") as f:
        json.dump(answer, f)


main()
