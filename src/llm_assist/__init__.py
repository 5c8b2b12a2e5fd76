"""llm-assist: PDM-Closed + LLM planning and a nuPlan-faithful closed-loop evaluation stack."""

__version__ = "0.1.0"
