"""The paper's study on the simulator: its protocol (:mod:`.protocol`), the resumable sweep, the
per-case analyses, the report (figures, summary), the calibration, animations, and the package's
file I/O (:mod:`.io`)."""
