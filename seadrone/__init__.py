"""SeaDrone MPC: code-generated nonlinear MPC for a rudderless twin-thruster survey boat.

The control loop, drawn once::

      +-------------------- state (ENU: x, y, yaw, u, v, r) ---------------------+
      |                                                                           |
      v                                                                           |
  guidance (route -> reference)  ->  MPC solve (generated C via cffi)  ->  thrust  |
      ^                                 ^                                 |        |
      |                                 |                 firmware_bridge: N -> PWM |
   goal / waypoints             obstacle tracks                           v        |
                                                       control unit / plant --------+

``plan = controller.step(state)``; ``state = plant.step(thrust, dt)``.

Sub-packages (the folder says where it runs):

* ``seadrone.design``          workstation only (casadi): model, OCP, code generation, bench
* ``seadrone.generated``       committed C solver, header and manifest
* ``seadrone.runtime``         Raspberry Pi (no casadi): solver binding, guidance, simulation
* ``seadrone.firmware_bridge`` Raspberry Pi: vessel profiles, truth plant, MAVLink
"""

__version__ = "0.1.0"
