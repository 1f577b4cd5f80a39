"""VLM backends (OpenAI-compatible, Anthropic, Gemini, replay; the oracle lives in
``moka_rt.reasoning.oracle``), their common request/reply types, recording and the budget."""
