"""Map networks (GG-CNN style): each maps an image to per-pixel quality, cos 2θ, sin 2θ and width.

Every architecture here has forward(x) -> (q, cos2θ, sin2θ, width), each [B, 1, S, S], the contract of
DESIGN.md section 3, so the shared map adapter (graspsim.map_adapter) feeds and decodes all of them.
"""

from graspsim_policies.networks.ggcnn import GGCNN
from graspsim_policies.networks.ggcnn2 import GGCNN2
from graspsim_policies.networks.grconvnet import GRConvNet

INPUT_CHANNELS = {"depth": 1, "rgb": 3, "rgbd": 4}

__all__ = ["GGCNN", "GGCNN2", "GRConvNet", "INPUT_CHANNELS"]
