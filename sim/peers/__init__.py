"""Learned peers run on gaussgrasp's own scenes, for comparison: VGN (Breyer et al., CoRL 2020),
its network written in JAX (:mod:`sim.peers.vgn`) on a TSDF fused from the simulated depth views
(:mod:`sim.peers.tsdf`).

The weights are not part of gaussgrasp: VGN's released ``vgn_conv.pth`` (BSD-3-Clause, ETH
Zurich ASL; in ``ethz-asl/vgn`` at commit b47ab53, ``assets/models/``) is loaded from a path the
user gives. Reading a ``.pth`` needs PyTorch (the ``peer`` extra); :func:`sim.peers.vgn.convert`
writes the weights once to a ``.npz`` that needs nothing but NumPy.
"""
