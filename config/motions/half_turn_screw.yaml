# half turn about the tool axis while moving 0.1 m along it
# Starts at the ready pose of the fake Panda.
frame_id: panda_link0
keypoints:
- position: [0.30689, 0.0, 0.38688]
  orientation: [0.0, -1.0, 0.0, 0.0]
