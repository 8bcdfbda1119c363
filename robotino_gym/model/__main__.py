"""``python -m robotino_gym.model``: the motor plant calibrated against the identified response."""

from robotino_gym.model.calibration import calibration_report

print("motor plant, default inner loop: first-order fits of step responses")
print("(identified on the robot, thesis 4.7: k = 0.90, T = 0.050 s)")
for row in calibration_report():
    print(
        f"  {row['axis']:9s} step {row['step']:.1f} {row['unit']:5s}  "
        f"k = {row['k']:.3f}  T = {row['T_s']:.4f} s"
    )
