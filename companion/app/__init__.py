"""The application: the control loop, calibration, records, plots and the ``slalom`` command."""
