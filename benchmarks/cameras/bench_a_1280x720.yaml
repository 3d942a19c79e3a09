%YAML:1.0
---
camera_name: "bench_a_1280x720_f900_1.8m_22deg_roll1_yaw-1.5"
image_width: 1280
image_height: 720
camera_matrix: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 900., 0., 640., 0., 900., 360., 0., 0., 1. ]
distortion_coefficients: !!opencv-matrix
   rows: 1
   cols: 5
   dt: d
   data: [ 0., 0., 0., 0., 0. ]
mount_height_mm: 1800.
mount_pitch_deg: 22.
mount_roll_deg: 1.
mount_yaw_deg: -1.5
mount_lateral_mm: 0.
mount_forward_mm: 0.
implement_lateral_mm: 0.
implement_forward_mm: -1500.
