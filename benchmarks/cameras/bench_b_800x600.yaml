%YAML:1.0
---
camera_name: "bench_b_800x600_f600_1.2m_45deg"
image_width: 800
image_height: 600
camera_matrix: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 600., 0., 400., 0., 600., 300., 0., 0., 1. ]
distortion_coefficients: !!opencv-matrix
   rows: 1
   cols: 5
   dt: d
   data: [ 0., 0., 0., 0., 0. ]
mount_height_mm: 1200.
mount_pitch_deg: 45.
mount_roll_deg: 0.
mount_yaw_deg: 0.
mount_lateral_mm: 0.
mount_forward_mm: 0.
implement_lateral_mm: 0.
implement_forward_mm: -800.
