# The CasADi NLP back-end (multiple shooting) instead of the OSQP LTV-QP; everything else as MPCConfig's
# defaults (mpc/config.py). backend: ipopt | fatrop. Set jit: true to compile (needs a C compiler).
backend: fatrop
