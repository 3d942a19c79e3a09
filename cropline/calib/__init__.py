"""Camera calibration: checkerboard corners, Zhang intrinsics with a quality verdict and report, the stereo pair,
the camera's mount on the tractor, and synthetic boards with known truth for testing all of it.

Modules: :mod:`~cropline.calib.board` (the target), :mod:`~cropline.calib.images` (views from files and videos),
:mod:`~cropline.calib.corners` (detection, order, filtering), :mod:`~cropline.calib.intrinsics` (Zhang),
:mod:`~cropline.calib.verdict` and :mod:`~cropline.calib.report` (is it good?), :mod:`~cropline.calib.outputs`
(files), :mod:`~cropline.calib.stereo`, :mod:`~cropline.calib.mount`, :mod:`~cropline.calib.synthetic`.
"""
