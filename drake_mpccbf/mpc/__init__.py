"""The MPC-CBF of eq. (20)-(26): the problem every solver mode shares, and the solver modes."""
