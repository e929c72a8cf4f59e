"""Render back ends behind one interface: the OpenGL rasterizer and the Mitsuba path tracer."""
