"""`table_cleaning --oracle-mask`: the target's ground-truth mask in place of the network's.

Execution measured apart from grounding (the paper's Table 4). The demo plays perception for
the trial, on the newest camera frame: the shipped network (or --checkpoint) computes its grasp
maps for the instruction as usual, and the grasps are decoded on the ground-truth mask instead
of the predicted one (Predictor.grasps_on_mask: the perception node's grasp decoding, as
`crog evaluate --mask-source gt` does it). The ground-truth mask and those grasps go to the
executor as perception's would, so the 3D check, the geometric top-up from the mask, planning
and execution are the ones under test.
"""
from __future__ import annotations

import time

import numpy as np

from crog_msgs.msg import Grasp, ReferringGrasp
from crog_ros.nodes.common import EVENT_QOS, RELIABLE_QOS
from crog_ros.nodes.convert import color_from_msg, image_msg


class OraclePerception:
    def __init__(self, client, checkpoint: str = "", top_k: int = 5):
        from sensor_msgs.msg import Image

        from crog_ros.model.predictor import Predictor

        self.client, self.top_k = client, int(top_k)
        self.predictor = Predictor.load(checkpoint or None, use_selector=False, name_prior="off")
        self.mask_pub = client.create_publisher(Image, "/crog/mask", RELIABLE_QOS)
        self.grasp_pub = client.create_publisher(ReferringGrasp, "/crog/grasps", EVENT_QOS)

    def grasps(self, rgb: np.ndarray, text: str, mask: np.ndarray) -> np.ndarray:
        """The network's grasps for `text`, decoded on `mask` (rows as decode_grasps)."""
        return self.predictor.grasps_on_mask(rgb, text, mask, self.top_k)

    def send(self, text: str, target_mask: np.ndarray, request_id: str) -> float:
        """Publish the mask and the grasps of the newest frame; returns the wall time sent."""
        msg = self.client.last_color_msg()
        if msg is None:
            raise RuntimeError("no camera frame for the oracle request")
        rgb = color_from_msg(msg)
        mask = np.asarray(target_mask, bool)
        rows = self.grasps(rgb, text, mask)
        self.mask_pub.publish(image_msg(mask.astype(np.uint8) * 255, "mono8", msg.header))
        time.sleep(0.05)  # the mask first: the executor matches it to the request's stamp
        req = ReferringGrasp(header=msg.header, request_id=request_id, instruction=text,
                             mask_area=int(mask.sum()))
        req.grasps = [Grasp(x=float(r[0]), y=float(r[1]), width=float(r[2]), height=float(r[3]),
                            angle=float(r[4]), quality=float(r[5])) for r in rows]
        sent = time.monotonic()
        self.grasp_pub.publish(req)
        return sent
