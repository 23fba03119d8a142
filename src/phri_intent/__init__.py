"""phri-intent: human motion-intention prediction for physical human-robot interaction.

Implements Franceschi et al., "Predicting human motion intention for pHRI assistive
control": a Cartesian impedance robot, a cooperative game-theoretic (LQ-CGT) assistive
controller, an LSTM+FC predictor of the person's next 0.4 s, its iterative closed-loop
training and transfer learning, and a simulated operator to run it all without a robot.
"""

__version__ = "0.1.0"

#: Control period of the paper's UR5 setup (s).
DT = 0.008
