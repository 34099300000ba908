# half a turn about the base z axis (the TCP circles the base, the tool turns with it)
# Starts at the ready pose of the fake Panda.
frame_id: panda_link0
keypoints:
- position: [-0.30689, 0.0, 0.48688]
  orientation: [0.0, 1.0, 0.0, 0.0]
