# 0.4 m translation asked in 0.1 s (infeasible: stretched to the fastest feasible timing)
# Starts at the ready pose of the fake Panda.
frame_id: panda_link0
keypoints:
- position: [0.30689, 0.4, 0.48688]
  orientation: [1.0, 0.0, 0.0, 0.0]
  duration: 0.1
