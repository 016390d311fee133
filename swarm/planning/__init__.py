"""The paper's method as pure numerics (numpy, scipy, cvxpy, numba; never MuJoCo, files or the terminal).

formation  displacement constraints and the follower matrix (Omega_f, Omega_bar_f, Omega_hat_f)
graph      neighbour sets and weights for any nominal point cloud
lattice    large localizable lattice formations
maneuver   keyframed a(t), Q(t), b(t), g_l(t) known to the leaders, as exact jets
targets    every agent's p* and the formation error of eq. (obj2), for evaluation
dynamics   m-th order integrator agents and the gains (LMIs, c1, c2)
laws       the leader law (vi2) and the four follower laws as compiled kernels
planner    the closed loop stepped by RK4, with the switching discretised
implicit   the implicit switching on the sparse stage-wise path
fused      the RK4 step as a few dense products for small systems
relay      the relay problem sigma in Sgn(a + Gam sigma), solved exactly
comm       lossy and delayed links between followers
design     keyframes computed from a corridor (``swarm design``)
"""
