"""Maps: the artefact, ARC-3 metadata, publishing to IPFS + minting, verification, resale."""
