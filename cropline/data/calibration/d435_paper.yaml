%YAML:1.0
---
camera_name: d435_color_left_paper
image_width: 640
image_height: 480
camera_matrix: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 421.52210000000002, 0., 332.45650000000001, 0.,
       411.45890000000003, 249.8554, 0., 0., 1. ]
distortion_coefficients: !!opencv-matrix
   rows: 1
   cols: 5
   dt: d
   data: [ 0., 0., 0., 0., 0. ]
mount_height_mm: 2500.
mount_pitch_deg: 30.
mount_roll_deg: 0.
mount_yaw_deg: 0.
mount_lateral_mm: 0.
mount_forward_mm: 0.
