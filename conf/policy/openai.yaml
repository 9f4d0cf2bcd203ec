# Any VLM behind an OpenAI-compatible chat-completions endpoint (g2p/remote.py): vLLM, SGLang,
# LMDeploy, a hosted model, or the trained model behind `python -m g2p.serve`.
name: openai
target: g2p.remote.OpenAIPolicy
params:
  base_url: http://127.0.0.1:8000/v1
  model: g2p
  api_key_env: OPENAI_API_KEY  # the environment variable holding the key (never the key itself)
  timeout: 60.0  # seconds per request
  retries: 5  # on 429 / 5xx / timeouts / connection errors, with exponential backoff
  backoff: 0.5
  guided: none  # regex: send the paradigm's output language as guided_regex (vLLM / SGLang)
  cache: ${runs}/cache/openai  # responses by (model, prompt, image hashes, decoding): reruns ask nothing twice
