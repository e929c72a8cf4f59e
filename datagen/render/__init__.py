"""The render stage: random cameras and lights, materials, reconstructor samples, previews."""
