"""Watching a run: an MCAP log (:mod:`~cropline.record.mcap_log`), the same channels live in Foxglove
(:mod:`~cropline.record.foxglove_live`) and the cab display web page (:mod:`~cropline.record.cab`).

Each is a :class:`cropline.offset.run.RunObserver`; the channels and their messages are defined once in
:mod:`~cropline.record.messages`. Nothing here is imported by the pipeline, and the optional packages (``mcap``,
``foxglove-sdk``) are imported only when their observer is used.
"""
