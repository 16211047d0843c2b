"""Driving behind a recorded leader: the paper's motion model (Eq. 12), closed-loop drives of any
controller, the reward and cost terms, and the ROLLOUT table every controller is compared in."""
