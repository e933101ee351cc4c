"""URDF models of the simulated workcell and the script that generates them."""
