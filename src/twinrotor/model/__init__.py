"""The TRMS plant model: electrical (Eqs. 1-11) and mechanical (Eqs. 12-54) parts."""
