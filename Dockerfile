# The companion in a container, installed as the README's quick start does.
#   docker build -t guidance-companion .
#   docker run --rm --network host guidance-companion run --config configs/arduplane.toml
FROM python:3.11-slim
WORKDIR /app
COPY pyproject.toml README.md ./
COPY companion ./companion
COPY sitl_mock ./sitl_mock
COPY configs ./configs
RUN python3 -m pip install --no-cache-dir -e '.[plots]'
ENTRYPOINT ["companion"]
CMD ["--help"]
