# a goal close to the base: panda_joint4 would leave its range, refused before motion
# Starts at the ready pose of the fake Panda.
frame_id: panda_link0
keypoints:
- position: [0.0, 0.15, 0.2]
  orientation: [1.0, 0.0, 0.0, 0.0]
