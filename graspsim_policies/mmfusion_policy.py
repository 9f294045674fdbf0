"""The grid-regression adapter: feeds a network with a 7 x 7 grid of grasp vectors ("Robust Robot Grasp
Detection in Multimodal Fusion") and maps its most probable cells back to observation pixels.

The multimodal-fusion net is not a map network (it emits one rectangle per 32 px block, not per-pixel maps), so
it does not go through graspsim.map_adapter.MapNetworkPolicy; it reuses that module's input preparation: the
square table crop (table_crop), resized to the input side, RGB in [0, 1] centred on its mean, depth inpainted,
mean-subtracted and clipped.  The paper gives no pixel normalisation (Sec. 4.1 says only that images were
cropped to 224 x 224), so the net sees what every graspsim network sees.
"""

from __future__ import annotations

import torch

from graspsim import GraspPrediction, Observation
from graspsim.map_adapter import check_crop_mode, images_needed, prepare_input
from graspsim.toolkit import wrap_angle
from graspsim_policies.networks.mmfusion import decode_grid


class GridRegressionPolicy:
    """Any [B, 7, G, G] grid network (graspsim_policies.networks.mmfusion layout) as a graspsim policy.

    predict returns the top_k cells ranked by graspable probability, each as a GraspPrediction in observation
    pixels with quality = that probability and height = the rectangle's height.  crop: the map adapter's crop
    mode (graspsim.map_adapter.CROP_MODES): "table" resizes the table square to input_size, "native" cuts
    input_size native pixels, for weights trained on Cornell-style crops at the dataset's pixel scale.
    """

    def __init__(
        self,
        module: torch.nn.Module,
        input_kind: str = "rgbd",
        input_size: int = 224,
        name: str = "mmfusion",
        top_k: int = 1,
        w_max: float | None = None,
        h_max: float | None = None,
        crop: str = "table",
    ) -> None:
        self.needs = images_needed(input_kind)  # raises for an unknown kind
        self.crop = check_crop_mode(crop)
        self.inputs = input_kind  # the images the Rig renders for it
        if top_k < 1:
            raise ValueError(f"top_k must be at least 1, got {top_k}")
        self.module = module.eval()
        self.input_kind = input_kind
        self.input_size = int(input_size)
        self.name = name
        self.top_k = top_k
        self.w_max, self.h_max = w_max, h_max  # Eq. (3)'s normalisers; None: the input side, as in training

    def grid(self, x: torch.Tensor) -> torch.Tensor:
        with torch.no_grad():
            return self.module(x)[0]

    def predict(self, obs: Observation) -> list[GraspPrediction]:
        x, crop = prepare_input(obs, self.input_kind, self.input_size, crop=self.crop)
        grasps = decode_grid(self.grid(x), self.input_size, self.top_k, self.w_max, self.h_max)
        out = []
        for g in grasps:
            u, v = crop.to_observation(g.y, g.x)
            # the crop is resized by the same factor along both axes, so the angle carries over unchanged
            out.append(
                GraspPrediction(u, v, wrap_angle(g.angle), g.width * crop.scale, g.probability, g.height * crop.scale)
            )
        return out
