"""The observers that ``cropline offset``'s ``--log``, ``--foxglove`` and ``--serve`` ask for, built in one place."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from cropline.errors import InputError
from cropline.offset.run import RunObserver
from cropline.record.endpoint import is_loopback
from cropline.record.messages import RunEncoder


def build_observers(*, log: str | Path | None = None, log_every: int = 1, log_quality: int = 75,
                    foxglove: tuple[str, int] | None = None, serve: tuple[str, int] | None = None,
                    serve_public: bool = False, handoff_stats: Callable[[], dict] | None = None,
                    echo: Callable[[str], None] = print) -> list[RunObserver]:
    """The observers for these options; servers are started (their addresses echoed) before the run.

    ``log_every`` / ``log_quality`` apply to the log and the live Foxglove channels alike (one encoding per frame,
    shared). Binding a server to a non-loopback address needs ``serve_public`` and echoes a warning.
    """
    for option, endpoint in (("--foxglove", foxglove), ("--serve", serve)):
        if endpoint is not None and not is_loopback(endpoint[0]):
            if not serve_public:
                raise InputError(f"{endpoint[0]} is not a loopback address and the server has no authentication",
                                 field=option, hint="add --serve-public to serve it to the network anyway")
            echo(f"warning: {option} serves {endpoint[0]}:{endpoint[1]} to the network without authentication: "
                 f"anyone who can reach it sees the run")
    observers: list[RunObserver] = []
    encoder = RunEncoder(every=log_every, quality=log_quality)
    if log is not None:
        from cropline.record.mcap_log import McapLogger, _import_mcap

        _import_mcap()  # fail before the first frame
        observers.append(McapLogger(log, encoder=encoder))
    if foxglove is not None:
        from cropline.record.foxglove_live import FoxgloveLive

        live = FoxgloveLive(*foxglove, encoder=encoder)
        observers.append(live)
        echo(f"foxglove: {live.url} (Foxglove: Open connection → Foxglove WebSocket)")
    if serve is not None:
        from cropline.record.cab import CabDisplay

        try:
            cab = CabDisplay(*serve, public=serve_public, handoff_stats=handoff_stats)
        except OSError as exc:
            for obs in observers:
                getattr(obs, "stop", lambda: None)()
            raise InputError(f"cannot serve on {serve[0]}:{serve[1]}: {exc.strerror or exc}", field="--serve") from None
        observers.append(cab)
        echo(f"cab display: {cab.url}")
    return observers
