"""Synthetic characters: random anny bodies in poses with limbs against the body or crossed."""
