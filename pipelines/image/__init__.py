"""Image deformation: handles lifted from pixels, weights on the reconstruction, the deformed
object rendered with the input's camera, inpainted and composited (`popout deform-image`)."""
