"""A contact sheet of every object in a set (`graspsim objects --set NAME --sheet FILE.png`)."""

from __future__ import annotations

from pathlib import Path

import cv2
import mujoco
import numpy as np
from dm_control import mjcf

from graspsim.scene.objects import ObjectSpec
from graspsim.scene.tabletop import _add_objects, compile_mjcf, object_name

TILE = 240
COLUMNS = 6


def render_objects_sheet(objects: tuple[ObjectSpec, ...], out: str | Path, title: str = "") -> None:
    root = mjcf.RootElement(model="object_sheet")
    root.compiler.angle = "radian"
    root.visual.get_children("global").offwidth = TILE
    root.visual.get_children("global").offheight = TILE
    root.visual.headlight.ambient = [0.35, 0.35, 0.35]
    root.asset.add(
        "texture",
        name="grid",
        type="2d",
        builtin="checker",
        width=128,
        height=128,
        rgb1=[0.82, 0.82, 0.84],
        rgb2=[0.76, 0.76, 0.78],
    )
    root.asset.add("material", name="grid", texture="grid", texrepeat=[40, 40])
    root.worldbody.add("geom", type="plane", size=[2, 2, 0.1], material="grid")
    root.worldbody.add("light", directional=True, pos=[0.3, -0.3, 1.0], dir=[-0.3, 0.3, -1.0], diffuse=[0.6] * 3,
                       castshadow=False)
    _add_objects(root, objects)
    model = compile_mjcf(root)
    data = mujoco.MjData(model)
    renderer = mujoco.Renderer(model, TILE, TILE)
    camera = mujoco.MjvCamera()
    tiles = []
    for _k, obj in enumerate(objects):
        mujoco.mj_resetData(model, data)
        adr = model.jnt_qposadr[model.joint(object_name(obj.id)).id]
        data.qpos[adr : adr + 7] = (0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0)
        mujoco.mj_forward(model, data)
        size = max(obj.extents)
        camera.lookat[:] = (0.0, 0.0, obj.height / 2)
        camera.distance = 2.2 * size + 0.05
        camera.azimuth, camera.elevation = 135.0, -35.0
        renderer.update_scene(data, camera)
        img = np.ascontiguousarray(renderer.render())
        ext = "x".join(f"{1000 * e:.0f}" for e in obj.extents)
        for text, y in (
            (obj.id, 16),
            (f"{obj.family}  {ext} mm", 34),
            ("graspable" if obj.graspable else "NOT graspable", 52),
        ):
            for colour, thick in (((255, 255, 255), 3), ((20, 20, 20), 1)):
                cv2.putText(img, text, (6, y), cv2.FONT_HERSHEY_SIMPLEX, 0.42, colour, thick, cv2.LINE_AA)
        tiles.append(img)
    renderer.close()
    while len(tiles) % COLUMNS:
        tiles.append(np.full((TILE, TILE, 3), 255, np.uint8))
    rows = [np.concatenate(tiles[i : i + COLUMNS], axis=1) for i in range(0, len(tiles), COLUMNS)]
    sheet = np.concatenate(rows, axis=0)
    if title:
        banner = np.full((36, sheet.shape[1], 3), 40, np.uint8)
        cv2.putText(banner, title, (8, 25), cv2.FONT_HERSHEY_SIMPLEX, 0.7, (255, 255, 255), 1, cv2.LINE_AA)
        sheet = np.concatenate([banner, sheet], axis=0)
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(out), cv2.cvtColor(sheet, cv2.COLOR_RGB2BGR))
