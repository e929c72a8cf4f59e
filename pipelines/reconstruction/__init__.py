"""The pixel-aligned implicit reconstructor (PIFu shape + Tex-PIFu texture) and its tools."""
