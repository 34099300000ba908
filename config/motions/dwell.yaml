# move, hold still 0.5 s (a repeated keypoint with a duration), move back
# Starts at the ready pose of the fake Panda.
frame_id: panda_link0
keypoints:
- position: [0.40689, 0.0, 0.48688]
  orientation: [1.0, 0.0, 0.0, 0.0]
- position: [0.40689, 0.0, 0.48688]
  orientation: [1.0, 0.0, 0.0, 0.0]
  duration: 0.5
- position: [0.30689, 0.0, 0.48688]
  orientation: [1.0, 0.0, 0.0, 0.0]
