"""Factory calibration of the IMU (book ch. 7 and appendix A) and compensation with it (ch. 4).

* :mod:`~testbed.calibration.coefficients` -- the eq. 7.1 coefficients: names, SI units,
  the grade's spread, the realized values in a sensor-model record.
* :mod:`~testbed.calibration.table` -- the procedures (``six-position``,
  ``twelve-position``, ``rate-table``, ``full``) and the truth of an IMU on the table at a
  known place.
* :mod:`~testbed.calibration.estimate` -- :func:`~testbed.calibration.estimate.calibrate`:
  run the project's IMU model on the table truth and estimate every coefficient with its
  sigma by generalized least squares; what the procedure cannot separate is unobservable.
* :mod:`~testbed.calibration.calfile` -- calibration files (JSON): write, load and check.
* applying a calibration -- raw increments -> compensated increments (the error model
  inverted exactly) -- is the navigator's: :func:`testbed.nav.calibration.apply_calibration`
  (``testbed.calibration.compensate.compensate`` is the same function).
* :mod:`~testbed.calibration.zupt` -- appendix A: accelerometer scale factors from the
  zero-velocity stops of a land vehicle on a known track.

``testbed calibrate`` is :mod:`testbed.cli.calibrate`.

Imports nothing heavy at package level.  The navigator imports nothing of this package: it
takes the calibration it is given (:class:`~testbed.calibration.calfile.Calibration`).
"""
