# a square in a vertical plane, corners blended within blend_tolerance
# Starts at the ready pose of the fake Panda.
frame_id: panda_link0
keypoints:
- position: [0.30689, 0.2, 0.48688]
  orientation: [1.0, 0.0, 0.0, 0.0]
- position: [0.30689, 0.2, 0.28688]
  orientation: [1.0, 0.0, 0.0, 0.0]
- position: [0.30689, 0.0, 0.28688]
  orientation: [1.0, 0.0, 0.0, 0.0]
- position: [0.30689, 0.0, 0.48688]
  orientation: [1.0, 0.0, 0.0, 0.0]
