"""GNSS as an offset source: NMEA GGA/RMC/VTG, an A-B line and cross-track error (:mod:`cropline.gnss.nmea`), and
its blend with the vision offset (:mod:`cropline.gnss.fusion`). Nothing is imported here."""
