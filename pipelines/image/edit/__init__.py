"""`popout edit`: a local web page for 3D-aware image editing and the HTTP API it uses."""
