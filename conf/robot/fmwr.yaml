# Four-mecanum-wheel robot (MODEL.md §3.7 defaults). Torque-driven; mode "idc".
kind: fmwr             # fmwr (torque-driven) | point_mass
m_b: 30.0              # body mass [kg] (m_b0; MODEL.md §3.7)
m_w: 1.0               # mass of each mecanum wheel [kg]
r: 0.075               # wheel radius [m]
a: 0.20                # half wheelbase, x [m] (L = a + b)
b: 0.20                # half track, y [m]
I_w: 0.004             # wheel spin inertia about the axle, gear-reflected rotor included [kg m²]
I_b: 1.3               # body yaw inertia [kg m²]
b_v: 0.01              # wheel viscous friction [N m s/rad]
tau_c: 0.20            # wheel Coulomb friction [N m]
eps: 0.1               # tanh smoothing of sgn in the Coulomb friction [rad/s]
dtau_max: 1.0          # torque increment limit per 0.02 s control step [N m] (action range [-1, 1] x this)
tau_max: 2.0           # absolute torque limit per wheel [N m]
radius: 0.36           # collision disc radius r_R [m]
v_max: 1.5             # point mass: velocity action bound per axis [m/s]
