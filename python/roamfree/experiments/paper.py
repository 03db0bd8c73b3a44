"""The numbers the ROAMFREE paper (Cucci & Matteucci, JOSER 5(1), 2014) reports for its
section 6 experiment, to print beside the reproduction's.

Table 1 lists the marker estimates of the calibration run against the Optitrack ground truth;
Table 2 the calibration estimates and the initial guesses (quaternions (w, x, y, z); for the
lasers only the z component is printed). The simulation takes the paper's *estimates* of
Table 2 and the *ground truth* of Table 1 as its true values
(:mod:`roamfree.sim.lurch`).
"""

from __future__ import annotations

import numpy as np

#: Table 1, the paper's marker estimates (m), M1..M14, x y z.
TABLE1_ESTIMATES = np.array(
    [
        [3.444, -0.320, 0.025],
        [2.596, -1.188, 0.018],
        [1.757, -2.062, 0.013],
        [0.700, -1.863, 0.014],
        [0.107, -1.203, 0.012],
        [-0.947, -1.012, 0.029],
        [-1.659, -0.400, 0.012],
        [-1.800, 1.096, 0.030],
        [-1.272, 2.097, 0.023],
        [-0.256, 2.391, 0.010],
        [0.841, 2.673, 0.030],
        [1.823, 2.404, 0.032],
        [2.714, 1.566, 0.025],
        [3.599, 0.747, 0.034],
    ]
)
#: Table 1's last column: distance of each estimate from the ground truth (cm).
TABLE1_ERRORS_CM = np.array(
    [9.709, 10.945, 14.155, 4.377, 2.498, 2.908, 8.402, 8.364, 8.580, 12.925, 15.056, 11.084, 10.721, 13.274]
)

#: Table 2: (paper's estimate, initial guess) of each calibration parameter.
TABLE2_R = (0.159, 0.150)
TABLE2_L = (0.545, 0.500)
TABLE2_CAMERA = ((0.3641, -0.5837, -0.5940, 0.4108), (0.0, 0.0, 0.0, 1.0))
TABLE2_LASER_LEFT_QZ = (0.5966, 0.7071)
TABLE2_LASER_RIGHT_QZ = (-0.6659, -0.7071)

#: Section 6: each calibration problem had ~5000 edges and was solved by Levenberg-Marquardt
#: in less than 2 s; online, a 10 s window estimated at 10 Hz with 5 Gauss-Newton iterations.
CALIBRATION_EDGES = 5000
CALIBRATION_SECONDS = 2.0
