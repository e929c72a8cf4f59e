"""Shape families of watertight non-human characters (`datagen creatures`).

A family module (`datagen.creatures.families`) draws parameters and builds a `Body`: bones,
the manifold3d solids they carry, joint motions and contacts. `rest` unions the solids once,
`posing` moves those vertices by skinning, `checks` tests each pose, `writer` is the stage.
"""
