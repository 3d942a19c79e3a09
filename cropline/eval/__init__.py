"""Evaluation: score what cropline produces against ground truth.

- :mod:`cropline.eval.crda` — the Crop Row Detection Accuracy metric of the Crop Row Benchmark Dataset (CRBD)
  and readers/writers for its ``.crp`` ground-truth and ``.tmg`` result files;
- :mod:`cropline.eval.crbd` — runs a row detector over a CRBD folder and scores it;
- :mod:`cropline.eval.offset_eval` — compares an ``offset`` run's CSV with a synthetic drive's ground truth.

Nothing is imported here, so ``import cropline.eval`` stays cheap; import the module you need.
"""
