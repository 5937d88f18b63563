"""One Stewart leg: kinematics, the paper's dynamic model and its controllers.

Depends on numpy, scipy and osqp only: nothing here knows of PyBullet or Zenoh.
"""
