"""The paper's deformation benchmark: protocol, methods, metrics, report tables and figures."""
