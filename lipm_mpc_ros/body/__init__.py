"""A real humanoid body walking on the controller, offline (issue 21).

The controller walks its own pendulum everywhere else; here it walks a full
multi-body humanoid (the Unitree G1 or the PAL TALOS of ``example-robot-data``)
in MuJoCo, closed loop, without ROS:

* :mod:`.preset`: a robot preset (``config/robots/<name>.yaml``): which model,
  its soles, its stance (CoM height, foot spacing, posture), its servo gains,
  the controller settings of its size. Plain YAML, no MuJoCo.
* :mod:`.model`: the preset's URDF compiled into MuJoCo through ``mujoco.MjSpec``
  with a free joint, position servos within the URDF's effort limits, box soles
  of the real foot size and a floor; what the body measures (whole-body CoM and
  its velocity, the CoP from the contact forces, the soles' poses).
* :mod:`.whole_body`: differential inverse kinematics each control tick
  (``mink``): CoM, both soles, pelvis and torso orientation, posture, joint
  limits.
* :mod:`.stabilizer`: the DCM feedback between the MPC and the IK that closes
  the loop on the measured body. ROS-free and MuJoCo-free, like the core.
* :mod:`.walk`: the offline closed loop (MPC → stabilizer → IK → servos →
  MuJoCo → measurements → MPC) and its figures.

Only :mod:`.model`, :mod:`.whole_body` and :mod:`.walk` import MuJoCo (an
optional dependency: ``pip install mujoco mink example-robot-data daqp``); this
``__init__`` imports nothing, so :mod:`.preset` and :mod:`.stabilizer` load
without it.
"""
