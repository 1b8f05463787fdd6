#!/usr/bin/env python3
"""Writes tests/dataset_fixture_lerobot with LeRobot 0.6.1 itself (LeRobotDataset.create,
add_frame, save_episode): two 5-frame episodes, 7-dim state / action / action.velocity,
a 16 x 12 image feature. Usage: python make_dataset_fixture.py OUT_DIR (must not exist).
"""
import sys
import numpy as np
from lerobot.datasets.lerobot_dataset import LeRobotDataset
names=[f"joint_{i}" for i in range(1,7)]+["gripper"]
features={
 "observation.state":{"dtype":"float32","shape":(7,),"names":names},
 "action":{"dtype":"float32","shape":(7,),"names":names},
 "action.velocity":{"dtype":"float32","shape":(7,),"names":names},
 "observation.images.front":{"dtype":"image","shape":(12,16,3),"names":["height","width","channels"]},
}
ds=LeRobotDataset.create(repo_id="tonav/lerobot-made", fps=30, root=sys.argv[1], features=features, use_videos=False, robot_type="piper")
for e in range(2):
    for k in range(5):
        q=np.arange(7,dtype=np.float32)*0.1+k*0.01+e
        ds.add_frame({"observation.state":q,"action":q+0.5,"action.velocity":-q,
            "observation.images.front":np.full((12,16,3),k*10+e,dtype=np.uint8),"task":["close the drawer","turn on the lamp"][e]})
    ds.save_episode()
ds.finalize()
print("written")
