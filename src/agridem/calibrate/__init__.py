"""Campaigns, sensitivity and calibration: from measured angles to microparameters.

* :mod:`agridem.calibrate.campaign` - many lab-test runs on Dask (a LocalCluster or an
  existing cluster), each a task of the results store, resumable after a kill;
* :mod:`agridem.calibrate.store` - the SQLite results store (``DIR/store.sqlite``);
* :mod:`agridem.calibrate.tasks` - a task's key, canonical config and worker-side run;
* :mod:`agridem.calibrate.sensitivity` - one parameter at a time (paper Figures 8, 9,
  13, 14; Table 3's base values and ranges);
* :mod:`agridem.calibrate.search` - the bracketing root search on a monotone response;
* :mod:`agridem.calibrate.calibration` - mu (and mu_roll) on the ring shear angle, then
  k on the direct shear interface angle (paper 4.1.5, 4.2.5).

This layer sees a lab test only through :func:`agridem.lab.lab_test`, its config and its
result's observables (docs/architecture.md); the calibration sees it only through an
evaluation callback, so that it can be tried on a synthetic response.
"""
