"""The shape families, one module each: a parameter dataclass and `build(params) -> Body`
(registered in `datagen.creatures.registry`)."""
