"""The networks: plain ``nn.Module``s, trained by the LightningModules in :mod:`maskgd.training`."""
