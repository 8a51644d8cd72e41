# Four-mecanum-wheel robot (MODEL.md §3.7 defaults). Torque-driven; mode "idc".
kind: fmwr
m_b: 30.0
m_w: 1.0
r: 0.075
a: 0.20
b: 0.20
I_w: 0.004
I_b: 1.3
b_v: 0.01
tau_c: 0.20
eps: 0.1
dtau_max: 1.0
tau_max: 2.0
radius: 0.36
v_max: 1.5
