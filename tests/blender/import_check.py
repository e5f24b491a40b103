"""Import a BVH or GLB into Blender and dump the bones' world head positions per frame.

Run by the tests as::

    blender -b --factory-startup --python tests/blender/import_check.py -- \
        --kind bvh|glb --file FILE --frames N --fps FPS --out OUT.json

Each importer runs with its default options (that is what a user gets)
unless ``--bvh-scale``, ``--axis-forward`` or ``--axis-up`` are given, so
the positions are in Blender's world: Z up, in Blender units (metres at the
default scale 1). OUT.json: ``{"bones": [names], "heads": [[[x, y, z] per
bone] per frame], "rest_heads": ..., "frame_start": k}``.

Two work-arounds for Debian's Blender 3.4 with a current Python and numpy:
its BVH importer opens the file in mode 'rU' (removed in Python 3.11), so the
module's ``open`` is replaced by one that drops the 'U'; its glTF importer
uses ``numpy.bool``, which numpy 1.24 to 1.26 lack, so it is defined.
"""

import argparse
import builtins
import json
import sys

try:
    import numpy
except ImportError:  # the BVH importer does without; the glTF importer will say so
    numpy = None
if numpy is not None and not hasattr(numpy, "bool"):
    numpy.bool = numpy.bool_

import bpy  # noqa: E402


def _open_without_u(file, mode="r", *args, **kwargs):
    return builtins.open(file, mode.replace("U", ""), *args, **kwargs)


def main(argv):
    p = argparse.ArgumentParser()
    p.add_argument("--kind", choices=["bvh", "glb"], required=True)
    p.add_argument("--file", required=True)
    p.add_argument("--frames", type=int, required=True)
    p.add_argument("--fps", type=float, required=True)
    p.add_argument("--out", required=True)
    p.add_argument("--bvh-scale", type=float, default=None, help="the BVH importer's Scale (default: its own, 1)")
    p.add_argument("--axis-forward", default=None, help="the BVH importer's Forward (default: its own, -Z)")
    p.add_argument("--axis-up", default=None, help="the BVH importer's Up (default: its own, Y)")
    a = p.parse_args(argv)

    scene = bpy.context.scene
    # Whole-number frame rates as Blender stores them (fps / fps_base).
    scene.render.fps = max(1, round(a.fps))
    scene.render.fps_base = scene.render.fps / a.fps
    for obj in list(bpy.data.objects):
        bpy.data.objects.remove(obj, do_unlink=True)

    if a.kind == "bvh":
        from io_anim_bvh import import_bvh

        import_bvh.open = _open_without_u
        options = {k: v for k, v in (("global_scale", a.bvh_scale), ("axis_forward", a.axis_forward),
                                     ("axis_up", a.axis_up)) if v is not None}
        bpy.ops.import_anim.bvh(filepath=a.file, **options)
        frame_start = 1  # the importer's default: BVH frame i is Blender frame 1 + i
    else:
        bpy.ops.import_scene.gltf(filepath=a.file)
        frame_start = None

    arms = [o for o in scene.objects if o.type == "ARMATURE"]
    if len(arms) != 1:
        raise SystemExit(f"expected one armature after import, got {[o.name for o in arms]}")
    arm = arms[0]
    if frame_start is None:
        action = arm.animation_data.action
        frame_start = int(round(action.frame_range[0]))
    names = [b.name for b in arm.pose.bones]
    rest = [list(arm.matrix_world @ arm.data.bones[n].head_local) for n in names]
    heads = []
    for i in range(a.frames):
        scene.frame_set(frame_start + i)
        heads.append([list(arm.matrix_world @ arm.pose.bones[n].head) for n in names])
    with open(a.out, "w") as f:
        json.dump({"bones": names, "heads": heads, "rest_heads": rest, "frame_start": frame_start,
                   "blender": bpy.app.version_string}, f)


main(sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else [])
