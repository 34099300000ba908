# 0 -> 120 -> 240 deg about the base z axis, 0.05 s per segment (the MPC window spans more than pi)
# Starts at the ready pose of the fake Panda.
frame_id: panda_link0
keypoints:
- position: [0.30689, 0.0, 0.48688]
  orientation: [0.5, 0.866025404, 0.0, 0.0]
  duration: 0.05
- position: [0.30689, 0.0, 0.48688]
  orientation: [-0.5, 0.866025404, 0.0, -0.0]
  duration: 0.05
