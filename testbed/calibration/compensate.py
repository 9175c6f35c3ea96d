"""The former home of :func:`testbed.nav.calibration.apply_calibration`, under the name the
README gave it: ``testbed.calibration.compensate.compensate(imu_df, calibration)``."""

from testbed.nav.calibration import apply_calibration as compensate

__all__ = ["compensate"]
