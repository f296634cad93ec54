"""The image encoder of a model: timm backbones, the trainable or frozen encoder and the
backbone weights read from a local file (their key layouts). It may import models/'s
batch contract and the top-level modules; never data/ or features/."""
