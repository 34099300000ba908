# Built-in demo motion for the Panda (sclerp-mpc simulate / send-keypoints).
# Starts at the arm's current TCP pose (the ready pose: [0.307, 0, 0.487], tool down).
# The first two segments are timed faster than the arm may turn (reference wz 2.6 rad/s
# against a 1.44 rad/s bound, and a C0 reference that steps its twist at every keypoint),
# so the MPC visibly holds twist and acceleration at their limits and cuts the corners it
# cannot take in time; the last segment is timed by the nominal speeds.
frame_id: panda_link0
keypoints:
  - position: [0.45, 0.30, 0.30]
    orientation: [0.8660254038, -0.5, 0.0, 0.0]      # tool down, turned 60 deg about z
    duration: 0.45
  - position: [0.45, -0.30, 0.45]
    orientation: [-0.909844, -0.37687, -0.16043, 0.066452]   # turned -45 deg, tilted 20 deg
    duration: 0.70
  - position: [0.307, 0.0, 0.487]
    orientation: [1.0, 0.0, 0.0, 0.0]            # back to the ready pose
