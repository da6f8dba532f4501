"""The paper-reproduction campaign: the claims scorecard (:mod:`.scorecard`), the sweep's report
(:mod:`.report`: figures, ``summary.md``, ``scorecard.json``), the voltage-cap fit and sensitivity
(:mod:`.calibration`), the controlled experiments (:mod:`.experiments`), and the scorecard under each
model variant (:mod:`.variants`, :mod:`.reproduction`)."""
