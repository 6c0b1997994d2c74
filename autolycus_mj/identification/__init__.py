"""System identification: fit coefficients, diagnose missing physics, synthesise concealed-effect campaigns."""
