# Table 1, zero-shot rows: any VLM behind an OpenAI-compatible endpoint (vLLM, SGLang, LMDeploy,
# a hosted model), evaluated with the paper's prompt and canvas and no training. Not part of
# experiments=[all] (it needs an endpoint); run it by name:
#   python -m experiments experiments=[table1_zero_shot] \
#     'overrides=["policy.params.base_url=http://gpu-node:8000/v1","policy.params.model=Qwen/Qwen2.5-VL-7B-Instruct"]'
# (the key, if the endpoint wants one, in the environment variable policy.params.api_key_env names).
artefact: "Table 1 (zero-shot rows): a VLM behind an OpenAI-compatible endpoint"
report: table
default: false
table:
  name: table1_zero_shot
  title: Zero-shot VLMs behind an OpenAI-compatible endpoint
  source: Table 1 (tab:r2r_rxr), zero-shot setting
  first_column: Method
  columns: [r2r.ne, r2r.oracle_success, r2r.success, r2r.spl, r2r.calls, r2r.remote_tokens,
            rxr.ne, rxr.success, rxr.spl, rxr.ndtw, rxr.calls, rxr.remote_tokens]
rows:
  zero_shot: {label: "Zero-shot VLM (policy.params.model)"}
eval: [policy=openai]
