%YAML:1.0
---
camera_name: "tune_c_1024x576_f760_2.0m_25deg_roll-0.5_yaw1"
image_width: 1024
image_height: 576
camera_matrix: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 760., 0., 512., 0., 760., 288., 0., 0., 1. ]
distortion_coefficients: !!opencv-matrix
   rows: 1
   cols: 5
   dt: d
   data: [ 0., 0., 0., 0., 0. ]
mount_height_mm: 2000.
mount_pitch_deg: 25.
mount_roll_deg: -0.5
mount_yaw_deg: 1.
mount_lateral_mm: 0.
mount_forward_mm: 0.
implement_lateral_mm: 0.
implement_forward_mm: -2000.
