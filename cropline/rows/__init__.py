"""Crop rows: from plant points or a vegetation mask to row lines.

:mod:`cropline.rows.image_rows` finds rows in image space, for views without a calibration (CRBD, the real maize
video). Ground-plane row fitting (tractor millimetres) lives beside it.
"""
