# no logger (eval.csv and summary.json are still written)
backend: none
