"""Teaching the embedded model: closed-loop labels from PDM's own parameter menu, LoRA training.

* :mod:`menu`: the documented candidate parameter sets and the replies that set them;
* :mod:`label`: one scenario labelled closed loop (every candidate simulated to the end);
* :mod:`dataset`: the JSONL dataset over many scenarios, resumable, plus OpenAI chat format;
* :mod:`model`, :mod:`lora`, :mod:`train`, :mod:`export`: SmolLM2 in JAX from the GGUF, LoRA
  fine-tuning on CPU, and the adapter written as a GGUF llama.cpp loads at run time.

The training modules need the ``train`` extra (jax, optax, gguf) and import it lazily.
"""
