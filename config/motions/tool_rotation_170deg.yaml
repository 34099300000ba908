# 170 deg about the tool axis (the short screw leaves the panda_joint7 range)
# Starts at the ready pose of the fake Panda.
frame_id: panda_link0
keypoints:
- position: [0.30689, 0.0, 0.48688]
  orientation: [0.087155743, -0.996194698, 0.0, 0.0]
