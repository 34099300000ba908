# screw with a large tool rotation: panda_joint7 ends near its limit
# Starts at the ready pose of the fake Panda.
frame_id: panda_link0
keypoints:
- position: [0.40689, 0.1, 0.38688]
  orientation: [0.540302306, -0.841470985, 0.0, 0.0]
