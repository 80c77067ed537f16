"""`mob audit`: rebuild every auction, payment and NFT lineage from chain data alone."""
