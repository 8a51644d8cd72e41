# Named, weighted reward terms (MODEL.md §6-7, Eqs. 18-25).
force: true            # R_f on (IDC-SRAN); false = the paper's "IDC" ablation
force_variant: goal    # goal (Eq. 18) | velocity_error (MODEL.md §6 variant)
social: true           # R_s from the learned MEDIRL reward (outputs/irl/<scene>/reward.pt)
social_path: null      # null: ${paths.outputs}/irl/<irl scene>/reward.pt
c_s: 1.0               # weight of R_s, the learned social reward (Eq. 25)
c_f: 0.05              # weight of R_f, the driving-force term (Eq. 18)
c_o: 0.01              # weight of R_o, the obstacle force term (Eqs. 19-21)
c_psi: 0.01            # weight of R_psi, the yaw regulariser
c_sq: 0.005            # weight of R_sq, the torque-square regulariser
c_coll: 10.0           # collision penalty weight (R_coll = -1)
c_com: 10.0            # completion reward weight (R_com = +1)
c_disc: 0.0            # optional intimate-zone penalty (MODEL.md §7.4), off as in the paper
c_acc: 0.0             # optional ride-comfort penalty (not in the paper): -c_acc per a_comfort of |a| above a_comfort,
c_time: 0.0            # optional time cost per second of episode (not in the paper; rewards.time_penalty), off
a_comfort: 0.3         # m/s², per decision (rewards.comfort_penalty; docs/DEVIATIONS.md "RL"); off as in the paper
F_eps: 1.0             # force dead zone of R_f and R_o [N]
v_pref: 1.3            # preferred speed of the velocity-error R_f [m/s]
d_act: 3.0             # R_o's activation distance [m] (Eq. 21)
