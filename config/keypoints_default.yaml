# Built-in demo motion for the Panda (sclerp-mpc simulate / send-keypoints).
# Starts at the arm's current TCP pose (the ready pose: [0.307, 0, 0.487], tool down).
# The first two segments are timed faster than the arm may move (reference twist about
# 1.5 m/s per axis against a 0.98 m/s bound), so the MPC visibly holds twist,
# acceleration and jerk at their limits; the last one is timed by the nominal speeds.
frame_id: panda_link0
keypoints:
  - position: [0.45, 0.30, 0.30]
    orientation: [0.866025, -0.5, 0.0, 0.0]      # tool down, turned 60 deg about z
    duration: 0.25
  - position: [0.45, -0.30, 0.45]
    orientation: [-0.909844, -0.37687, -0.16043, 0.066452]   # turned -45 deg, tilted 20 deg
    duration: 0.40
  - position: [0.307, 0.0, 0.487]
    orientation: [1.0, 0.0, 0.0, 0.0]            # back to the ready pose
