"""Deformation: bounded biharmonic weights, handles, blending handle motion, handle files."""
